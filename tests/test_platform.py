"""Tests of the platform description (pnmpc.platform), issue 2.

Conventions under test (docs/formats.md): ``G[0:3, i] = a_i``,
``G[3:6, i] = r_i x a_i - s_i kappa a_i``; ``f = c_f w^2``; the motor model
``J_r w_dot = tau_m - c_tau w^2``; the loader's refusals, each naming the file
and the key.
"""

from __future__ import annotations

import copy
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.optimize import linprog, lsq_linear

import pnmpc
from pnmpc import Platform, PlatformError, PnmpcError
from pnmpc.model import constant_thrust_rate_bounds, motor_torque_values, thrust_rate_bounds, thrust_rate_values

SQRT2 = math.sqrt(2.0)


# --------------------------------------------------------------------- helpers
def preset_dict(name: str) -> dict:
    """The shipped preset file, as a plain mapping that a test may edit."""
    text = (resources.files("pnmpc") / "presets" / f"{name}.yaml").read_text()
    return yaml.safe_load(text)


def write_yaml(tmp_path: Path, data: dict, name: str = "platform.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def hover_wrench(platform: Platform) -> np.ndarray:
    return np.array([0.0, 0.0, platform.mass * platform.gravity, 0.0, 0.0, 0.0])


def assert_hovers(platform: Platform) -> None:
    """Hover forces reproduce the level hover wrench and respect the thrust box."""
    G = platform.allocation_matrix()
    gamma = platform.hover_thrusts()
    lo, hi = platform.thrust_bounds
    w = hover_wrench(platform)
    # 1e-9 relative to the weight: the hover forces are an exact solution of a
    # well-conditioned 6 x n linear system, so only rounding (~1e-15) is allowed;
    # 1e-9 leaves six orders of magnitude of room but catches penalty/approximate solves.
    assert_allclose(G @ gamma, w, rtol=0, atol=1e-9 * platform.weight)
    assert np.all(gamma >= lo - 1e-12), (gamma, lo)
    assert np.all(gamma <= hi + 1e-12), (gamma, hi)


# A hand-built quadrotor with tilted rotors above the centre of mass, whose G is
# computed by hand below.  c_f = 1e-5, c_tau = 2e-7 -> kappa = 0.02 m.  Axes are
# given unnormalised (lengths 5, 10, 5, 0.5).  The tilts cancel in pairs, so equal
# thrusts hover.
HAND_YAML = """\
name: hand-built_1
mass: 0.5
inertia: [0.01, 0.012, 0.02]
propeller:
  thrust_coefficient: 1.0e-5
  drag_coefficient: 2.0e-7
  rotor_inertia: 2.0e-5
  speed_min: 100.0
  speed_max: 1000.0
  torque_min: 0.0
  torque_max: 0.15
rotors:
  - {position: [0.2, 0.0, 0.05], axis: [0, 3, 4], spin: 1}
  - {position: [0.0, 0.2, 0.05], axis: [6, 0, 8], spin: -1}
  - {position: [-0.2, 0.0, 0.05], axis: [0, -3, 4], spin: 1}
  - {position: [0.0, -0.2, 0.05], axis: [-0.3, 0, 0.4], spin: -1}
sensor:
  position: [0.0, 0.0, -0.05]
  rotation_rpy_deg: [180, 0, 0]
  fov_half_angle_deg: 40
"""
HAND_AXES = np.array([[0, 3, 4], [6, 0, 8], [0, -3, 4], [-0.3, 0, 0.4]], float)

# Hand computation (kappa = 0.02 m):
#  i  a_i            r_i x a_i              -s_i kappa a_i
#  0  [0, .6, .8]    [-0.03, -0.16, 0.12]   [0, -0.012, -0.016]
#  1  [.6, 0, .8]    [0.16, 0.03, -0.12]    [0.012, 0, 0.016]
#  2  [0, -.6, .8]   [0.03, 0.16, 0.12]     [0, 0.012, -0.016]
#  3  [-.6, 0, .8]   [-0.16, -0.03, -0.12]  [-0.012, 0, 0.016]
HAND_G = np.array(
    [
        [0.0, 0.6, 0.0, -0.6],
        [0.6, 0.0, -0.6, 0.0],
        [0.8, 0.8, 0.8, 0.8],
        [-0.03, 0.172, 0.03, -0.172],
        [-0.172, 0.03, 0.172, -0.03],
        [0.104, -0.104, 0.104, -0.104],
    ]
)


@pytest.fixture
def hand_platform(tmp_path) -> Platform:
    path = tmp_path / "hand.yaml"
    path.write_text(HAND_YAML)
    return Platform.from_yaml(path)


# --------------------------------------------------------------------- presets
@pytest.mark.parametrize(("name", "n", "rank"), [("quad_x", 4, 4), ("hex_tilted", 6, 6)])
def test_presets_load_with_expected_rank(name, n, rank):
    p = Platform.preset(name)
    assert p.n_rotors == n
    G = p.allocation_matrix()
    assert G.shape == (6, n)
    # Independent rank check with a relative SVD threshold (1e-8 of the largest
    # singular value): the smallest non-zero singular value of these G is O(1e-2).
    sv = np.linalg.svd(G, compute_uv=False)
    assert int(np.sum(sv > 1e-8 * sv[0])) == rank
    assert p.allocation_rank() == rank


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_preset_sensor_looks_down(name):
    s = Platform.preset(name).sensor
    # R_BS = Rx(180 deg) -> z_S = -z_B; exact up to cos/sin(pi) rounding (1e-15).
    assert_allclose(s.optical_axis, [0.0, 0.0, -1.0], atol=1e-12)
    assert_allclose(s.fov_half_angle, math.radians(40.0), rtol=1e-15)


def test_unknown_preset_lists_allowed(capsys):
    with pytest.raises(PlatformError) as info:
        Platform.preset("nope")
    msg = str(info.value)
    assert "nope" in msg and "quad_x" in msg and "hex_tilted" in msg
    assert capsys.readouterr() == ("", "")


# --------------------------------------------------------------------- allocation
def test_allocation_matrix_matches_hand_computation(hand_platform):
    # Hand values are exact decimals; only float rounding (~1e-16) separates them.
    assert_allclose(hand_platform.allocation_matrix(), HAND_G, rtol=0, atol=1e-14)


def test_axis_normalised_on_load(hand_platform):
    for rotor, a in zip(hand_platform.rotors, HAND_AXES):
        # normalisation is one division: rounding only
        assert_allclose(np.linalg.norm(rotor.axis), 1.0, rtol=1e-15)
        assert_allclose(rotor.axis, a / np.linalg.norm(a), rtol=0, atol=1e-15)


def test_quad_x_allocation_is_collinear_with_drag_moment():
    p = Platform.preset("quad_x")
    G = p.allocation_matrix()
    kappa = 1.1e-7 / 6.5e-6
    # Rotor positions (+-0.12, +-0.12, 0), axes +z: moment = [y, -x, -s kappa].
    expected = np.array(
        [
            [0, 0, 0, 0],
            [0, 0, 0, 0],
            [1, 1, 1, 1],
            [0.12, 0.12, -0.12, -0.12],
            [-0.12, 0.12, 0.12, -0.12],
            [-kappa, kappa, -kappa, kappa],
        ]
    )
    assert_allclose(G, expected, rtol=0, atol=1e-14)  # exact decimals, rounding only


# --------------------------------------------------------------------- hover
@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_preset_hover_forces(name):
    assert_hovers(Platform.preset(name))


def test_quad_x_hover_is_equal_split():
    p = Platform.preset("quad_x")
    # Symmetric quad: each rotor carries m g / 4 exactly (rounding only).
    assert_allclose(p.hover_thrusts(), np.full(4, 1.0 * 9.81 / 4), rtol=1e-12)


def test_hand_platform_hovers(hand_platform):
    assert_hovers(hand_platform)
    # G[2] = 0.8 for every rotor and the moments cancel in pairs: f_i = m g / 3.2.
    assert_allclose(hand_platform.hover_thrusts(), np.full(4, 0.5 * 9.81 / 3.2), rtol=1e-12)


def _tilted_hex_dict(tilts, mass, speed_min, radius=0.25):
    """Hexarotor, arms every 60 deg, rotor i tilted by tilts[i] about its arm."""
    rotors = []
    for i, t in enumerate(tilts):
        ang = math.pi / 3 * i
        arm = np.array([math.cos(ang), math.sin(ang), 0.0])
        # Rodrigues rotation of z_B about the (horizontal) arm: z cos t + (arm x z) sin t
        axis = np.array([0.0, 0.0, math.cos(t)]) + np.cross(arm, [0.0, 0.0, 1.0]) * math.sin(t)
        rotors.append({"position": (radius * arm).tolist(), "axis": axis.tolist(), "spin": 1 if i % 2 == 0 else -1})
    data = preset_dict("hex_tilted")
    data["name"] = "random_hex"
    data["mass"] = float(mass)
    data["propeller"]["speed_min"] = float(speed_min)
    data["rotors"] = rotors
    return data


def _lp_feasible(G, w, lo, hi) -> bool:
    res = linprog(np.zeros(G.shape[1]), A_eq=G, b_eq=w, bounds=list(zip(lo, hi)), method="highs")
    return res.status == 0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mags=st.lists(st.floats(math.radians(10), math.radians(40)), min_size=6, max_size=6),
    noise=st.lists(st.floats(-0.1, 0.1), min_size=6, max_size=6),
    mass=st.floats(0.5, 5.0),
    speed_min=st.floats(0.0, 500.0),
)
# Found by hypothesis: the unique exact hover forces put rotor 2 at 1.2842 N, below
# gamma_min = 1.2872 N, so this hexarotor cannot hover, yet it loads.
@example(
    mags=[0.515625, 0.17453292519943295, 0.388671875, 0.328125, 0.5, 0.51171875],
    noise=[0.0, 0.0, -0.095703125, 0.0, 0.0625, 0.0],
    mass=1.01953125,
    speed_min=445.0,
)
def test_random_tilt_hex_hover(mags, noise, mass, speed_min):
    tilts = [(-1) ** i * m + e for i, (m, e) in enumerate(zip(mags, noise))]
    data = _tilted_hex_dict(tilts, mass, speed_min)
    try:
        p = Platform.from_dict(data, source="random_hex.yaml")
    except PlatformError as exc:
        assert "random_hex.yaml" in str(exc) and "hover" in str(exc)
        # Refused: then no thrusts within a slightly *shrunk* box (0.1 % of the
        # range, to stay clear of borderline cases) may hold the hover wrench.
        # G is rebuilt here from docs/formats.md, independently of the loader.
        kappa = 1.1e-7 / 6.5e-6
        cols = []
        for r in data["rotors"]:
            pos, a = np.array(r["position"]), np.array(r["axis"]) / np.linalg.norm(r["axis"])
            cols.append(np.concatenate([a, np.cross(pos, a) - r["spin"] * kappa * a]))
        G = np.array(cols).T
        lo, hi = 6.5e-6 * speed_min**2, 6.5e-6 * 1100.0**2
        margin = 1e-3 * (hi - lo)
        w = np.array([0, 0, mass * 9.81, 0, 0, 0])
        assert not _lp_feasible(G, w, np.full(6, lo + margin), np.full(6, hi - margin)), (
            "refused a platform that can hover"
        )
        assume(False)
        return
    assert p.allocation_rank() == 6
    assert_hovers(p)


def test_redundant_platform_hover_is_exact_when_a_bound_is_active():
    """Collinear hexarotor (rank 4, n = 6) with its centre of mass 0.1 m off the
    rotor centre and speed_min 300 rad/s: the minimum-norm forces violate the
    lower thrust bound, but exact hover forces inside the box exist (an LP finds
    them).  The hover forces must hold the hover wrench to 1e-9 relative."""
    data = preset_dict("hex_tilted")
    data["name"] = "offset_hex"
    data["mass"] = 1.0
    data["propeller"]["speed_min"] = 300.0
    data["rotors"] = [
        {
            "position": [0.25 * math.cos(math.pi / 3 * i) + 0.1, 0.25 * math.sin(math.pi / 3 * i), 0.0],
            "axis": [0.0, 0.0, 1.0],
            "spin": 1 if i % 2 == 0 else -1,
        }
        for i in range(6)
    ]
    p = Platform.from_dict(data)
    G = p.allocation_matrix()
    lo, hi = p.thrust_bounds
    assert p.allocation_rank() == 4
    gamma_min_norm = np.linalg.pinv(G) @ hover_wrench(p)
    assert np.any(gamma_min_norm < lo)  # the case under test: a bound is active
    assert _lp_feasible(G, hover_wrench(p), lo, hi)
    assert_hovers(p)


def test_hex_that_just_cannot_hover_is_refused(tmp_path, capsys):
    """hex_tilted with speed_min 762.2 rad/s: gamma_min = 6.5e-6 * 762.2^2 = 3.77617 N,
    above every one of the unique (G is square and regular) exact hover forces,
    3.77588 .. 3.77590 N.  No thrusts in the box hold the hover wrench, so the
    loader must refuse it (docs/formats.md: "a platform that cannot hover")."""
    data = preset_dict("hex_tilted")
    data["propeller"]["speed_min"] = 762.2
    G = Platform.preset("hex_tilted").allocation_matrix()
    w = np.array([0, 0, 2.0 * 9.81, 0, 0, 0])
    assert np.linalg.solve(G, w).max() < 6.5e-6 * 762.2**2  # the premise, independently
    path = write_yaml(tmp_path, data, "almost.yaml")
    with pytest.raises(PlatformError) as info:
        Platform.from_yaml(path)
    assert str(path) in str(info.value) and "hover" in str(info.value)
    assert capsys.readouterr() == ("", "")


# --------------------------------------------------------------------- lateral force
def test_hex_tilted_produces_pure_lateral_force():
    p = Platform.preset("hex_tilted")
    G = p.allocation_matrix()
    lo, hi = p.thrust_bounds
    fx = 0.2 * p.weight  # 3.9 N, well inside the 6.4 N the LP says is reachable
    w = np.array([fx, 0.0, p.weight, 0.0, 0.0, 0.0])
    res = lsq_linear(G, w, bounds=(lo, hi), method="bvls", tol=1e-12)
    assert np.all(res.x >= lo - 1e-12) and np.all(res.x <= hi + 1e-12)
    # Exact solution exists (G is square and regular); 1e-8 of the weight
    # allows for the bounded solver's stopping tolerance only.
    assert_allclose(G @ res.x, w, rtol=0, atol=1e-8 * p.weight)


def test_quad_x_cannot_produce_lateral_force():
    p = Platform.preset("quad_x")
    G = p.allocation_matrix()
    lo, hi = p.thrust_bounds
    fx = 0.2 * p.weight
    w = np.array([fx, 0.0, p.weight, 0.0, 0.0, 0.0])
    res = lsq_linear(G, w, bounds=(lo, hi), method="bvls", tol=1e-12)
    # G[0] = 0, so the residual can never drop below |F_x|.
    assert np.linalg.norm(G @ res.x - w) >= 0.999 * fx
    # and no thrust pattern at all gives any x force
    assert_allclose(G[0:2], 0.0, atol=1e-15)


# --------------------------------------------------------------------- limits
def test_quad_x_thrust_to_weight_hand_computation():
    p = Platform.preset("quad_x")
    c_f, c_tau, tau_max, w_max = 6.5e-6, 1.1e-7, 0.2, 1100.0
    w_upper = min(w_max, math.sqrt(tau_max / c_tau))  # = 1100 (1348 from torque)
    assert w_upper == 1100.0
    expected = 4 * c_f * w_upper**2 / (1.0 * 9.81)  # 3.207
    # The LP optimum is a vertex (all rotors at the upper bound): solver tolerance ~1e-9.
    assert_allclose(p.thrust_to_weight(), expected, rtol=1e-7)


def test_thrust_to_weight_torque_limited(tmp_path):
    data = preset_dict("quad_x")
    data["propeller"]["torque_max"] = 0.1  # sqrt(0.1 / 1.1e-7) = 953.5 rad/s < 1100
    p = Platform.from_yaml(write_yaml(tmp_path, data))
    c_f, c_tau = 6.5e-6, 1.1e-7
    w_upper = min(1100.0, math.sqrt(0.1 / c_tau))
    assert w_upper < 1100.0
    _, w_hi = p.speed_bounds
    assert_allclose(w_hi, w_upper, rtol=1e-14)  # one sqrt: rounding only
    assert_allclose(p.thrust_bounds[1], c_f * w_upper**2, rtol=1e-14)
    assert_allclose(p.thrust_to_weight(), 4 * c_f * w_upper**2 / 9.81, rtol=1e-7)  # LP tolerance


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_gamma_bounds_from_speed_limits(name):
    p = Platform.preset(name)
    lo, hi = p.thrust_bounds
    # both presets: c_f 6.5e-6, speeds [100, 1100] (1100 < sqrt(0.2/1.1e-7) = 1348)
    assert_allclose(lo, 6.5e-6 * 100.0**2, rtol=1e-14)  # 0.065 N, rounding only
    assert_allclose(hi, 6.5e-6 * 1100.0**2, rtol=1e-14)  # 7.865 N


def test_hand_platform_gamma_bounds_torque_limited(hand_platform):
    lo, hi = hand_platform.thrust_bounds
    # w_upper = sqrt(0.15 / 2e-7) = 866 rad/s < 1000: gamma_max = c_f tau_max / c_tau = 7.5 N
    assert_allclose(lo, 1e-5 * 100.0**2, rtol=1e-14)
    assert_allclose(hi, 7.5, rtol=1e-14)


# --------------------------------------------------------------------- motor model
PRESETS = {name: Platform.preset(name) for name in ("quad_x", "hex_tilted")}


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
@settings(max_examples=50, deadline=None)
@given(
    frac=st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6),
    u=st.lists(st.floats(-500.0, 500.0), min_size=6, max_size=6),
)
def test_motor_conversions_round_trip(name, frac, u):
    p = PRESETS[name]
    n = p.n_rotors
    lo, hi = p.thrust_bounds
    gamma = lo + np.array(frac[:n]) * (hi - lo)
    u = np.array(u[:n])
    c_f, c_tau, J_r = p.thrust_coefficients, p.drag_coefficients, p.rotor_inertias

    w = p.speed_from_thrust(gamma)
    assert_allclose(w, np.sqrt(gamma / c_f), rtol=1e-14)
    # f -> w -> f: one sqrt and one square, rounding ~1e-16 relative
    assert_allclose(p.thrust_from_speed(w), gamma, rtol=1e-13)

    tau = motor_torque_values(p, gamma, u)
    # tau_m = J_r u / (2 c_f w) + c_tau w^2 (docs/formats.md); rounding only
    assert_allclose(tau, J_r * u / (2 * c_f * w) + c_tau * w**2, rtol=1e-12, atol=1e-15)
    # u -> tau -> u: |u| up to 500 N/s; the absolute error is ~eps * (|u| + 2 c_f w c_tau w^2/J_r)
    # where the second term is < 1e4 N/s, hence atol 1e-9 N/s.
    assert_allclose(thrust_rate_values(p, gamma, tau), u, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_gamma_dot_bounds_formula(name):
    p = PRESETS[name]
    lo, hi = p.thrust_bounds
    rng = np.random.default_rng(7)
    gamma = rng.uniform(lo, hi)
    c_f, c_tau, J_r = 6.5e-6, 1.1e-7, p.rotor_inertias
    w = np.sqrt(gamma / c_f)
    u_lo, u_hi = thrust_rate_bounds(p, gamma)
    # eq. 9: u in 2 c_f w (tau_lim - c_tau w^2) / J_r ; torque limits [0, 0.2] N m
    assert_allclose(u_lo, 2 * c_f * w * (0.0 - c_tau * w**2) / J_r, rtol=1e-12)
    assert_allclose(u_hi, 2 * c_f * w * (0.2 - c_tau * w**2) / J_r, rtol=1e-12)
    assert np.all(u_lo < 0) and np.all(u_hi > 0)  # can speed up and slow down inside the box
    # constant bounds are eq. 9 at the hover forces
    c_lo, c_hi = constant_thrust_rate_bounds(p)
    h_lo, h_hi = thrust_rate_bounds(p, p.hover_thrusts())
    assert_allclose(c_lo, h_lo, rtol=1e-14)
    assert_allclose(c_hi, h_hi, rtol=1e-14)


def test_gamma_dot_upper_bound_vanishes_at_torque_limited_top_speed(hand_platform):
    # At w_upper = sqrt(tau_max / c_tau) the motor's full torque just balances the drag.
    _, hi = hand_platform.thrust_bounds
    _, u_hi = thrust_rate_bounds(hand_platform, hi)
    # scale: 2 c_f w tau_max / J_r = 2e-5 * 866 * 0.15 / 2e-5 = 260 N/s; cancellation ~1e-13
    assert_allclose(u_hi, 0.0, atol=1e-9)


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_hover_torque_is_drag_torque(name):
    p = PRESETS[name]
    gamma = p.hover_thrusts()
    w = np.sqrt(gamma / 6.5e-6)
    tau = motor_torque_values(p, gamma, np.zeros(p.n_rotors))
    assert_allclose(tau, 1.1e-7 * w**2, rtol=1e-13)  # steady state: tau_m = c_tau w^2
    # i.e. kappa * f: 0.0169 m * 2.45 N for the quad
    assert_allclose(tau, (1.1e-7 / 6.5e-6) * gamma, rtol=1e-13)


# --------------------------------------------------------------------- identity
def test_fingerprint_equal_for_same_file_and_differs_after_change(tmp_path):
    data = preset_dict("hex_tilted")
    path = write_yaml(tmp_path, data)
    a, b = Platform.from_yaml(path), Platform.from_yaml(path)
    assert a is not b
    assert a.fingerprint() == b.fingerprint()
    assert hash(a) == hash(b)
    assert a == b
    assert a == Platform.preset("hex_tilted")  # same parameters, different source

    for edit in (
        lambda d: d.__setitem__("mass", 2.01),
        lambda d: d["propeller"].__setitem__("drag_coefficient", 1.2e-7),
        lambda d: d["rotors"][3].__setitem__("spin", 1),
        lambda d: d["sensor"].__setitem__("fov_half_angle_deg", 41),
    ):
        changed = copy.deepcopy(data)
        edit(changed)
        c = Platform.from_yaml(write_yaml(tmp_path, changed, "changed.yaml"))
        assert c.fingerprint() != a.fingerprint()
        assert c != a


# --------------------------------------------------------------------- refusals
def _set(path, value):
    """An edit of the quad_x mapping: set ``data[path...] = value``."""

    def edit(d):
        target = d
        for k in path[:-1]:
            target = target[k]
        target[path[-1]] = value

    return edit


def _delete(path):
    def edit(d):
        target = d
        for k in path[:-1]:
            target = target[k]
        del target[path[-1]]

    return edit


NOT_SYMMETRIC = [[0.01, 0.001, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.02]]
INDEFINITE = [[0.01, 0.02, 0.0], [0.02, 0.01, 0.0], [0.0, 0.0, 0.02]]  # eigenvalues 0.03, -0.01

BAD_EDITS = [
    ("zero_axis", _set(("rotors", 2, "axis"), [0, 0, 0]), "rotors[2].axis"),
    ("spin_0", _set(("rotors", 1, "spin"), 0), "rotors[1].spin"),
    ("spin_2", _set(("rotors", 1, "spin"), 2), "rotors[1].spin"),
    ("three_rotors", lambda d: d["rotors"].pop(), "rotors"),
    ("mass_zero", _set(("mass",), 0.0), "mass"),
    ("mass_negative", _set(("mass",), -1.0), "mass"),
    ("inertia_not_symmetric", _set(("inertia",), NOT_SYMMETRIC), "inertia"),
    ("inertia_indefinite", _set(("inertia",), INDEFINITE), "inertia"),
    ("inertia_negative_diag", _set(("inertia",), [0.01, -0.01, 0.02]), "inertia"),
    ("speed_min_eq_max", _set(("propeller", "speed_min"), 1100.0), "speed_min"),
    ("speed_min_gt_max", _set(("propeller", "speed_min"), 1200.0), "speed_min"),
    ("rotor_speed_min_gt_max", _set(("rotors", 3, "speed_min"), 2000.0), "rotors[3].speed_min"),
    ("torque_min_eq_max", _set(("propeller", "torque_min"), 0.2), "torque_min"),
    ("torque_min_gt_max", _set(("propeller", "torque_min"), 0.3), "torque_min"),
    ("cannot_hover", _set(("mass",), 1000.0), "rotors"),
    ("unknown_top_key", _set(("colour",), "red"), "colour"),
    ("unknown_rotor_key", _set(("rotors", 1, "colour"), "red"), "rotors[1].colour"),
    ("unknown_propeller_key", _set(("propeller", "pitch_in"), 4.5), "propeller.pitch_in"),
    ("missing_mass", _delete(("mass",)), "mass"),
    ("missing_rotor_spin", _delete(("rotors", 0, "spin")), "rotors[0].spin"),
    ("missing_thrust_coefficient", _delete(("propeller", "thrust_coefficient")), "thrust_coefficient"),
    ("missing_sensor", _delete(("sensor",)), "sensor"),
    ("mass_string", _set(("mass",), "heavy"), "mass"),
    ("mass_bool", _set(("mass",), True), "mass"),
    ("position_string", _set(("rotors", 0, "position"), [0.1, "a", 0.0]), "rotors[0].position"),
    ("c_f_string", _set(("propeller", "thrust_coefficient"), "big"), "thrust_coefficient"),
    ("fov_zero", _set(("sensor", "fov_half_angle_deg"), 0), "sensor.fov_half_angle_deg"),
    ("fov_90", _set(("sensor", "fov_half_angle_deg"), 90), "sensor.fov_half_angle_deg"),
    ("fov_negative", _set(("sensor", "fov_half_angle_deg"), -10), "sensor.fov_half_angle_deg"),
    ("fov_120", _set(("sensor", "fov_half_angle_deg"), 120), "sensor.fov_half_angle_deg"),
]


HINTS = {
    "cannot_hover": "hover",
    "spin_0": "+1 or -1",
    "spin_2": "+1 or -1",
    "three_rotors": "at least 4",
    "unknown_top_key": "allowed",
    "unknown_rotor_key": "allowed",
    "unknown_propeller_key": "allowed",
    "fov_zero": "(0, 90)",
    "fov_120": "(0, 90)",
    "missing_mass": "missing",
}


@pytest.mark.parametrize(("case", "edit", "key"), BAD_EDITS, ids=[c[0] for c in BAD_EDITS])
def test_bad_file_refused_naming_file_and_key(tmp_path, capsys, case, edit, key):
    data = preset_dict("quad_x")
    edit(data)
    path = write_yaml(tmp_path, data, f"{case}.yaml")
    with pytest.raises(PlatformError) as info:
        Platform.from_yaml(path)
    err = info.value
    assert isinstance(err, PnmpcError) and isinstance(err, ValueError)
    msg = str(err)
    assert str(path) in msg, msg
    assert key in msg, msg
    hint = HINTS.get(case)
    if hint:  # the message says what is allowed
        assert hint in msg, msg
    assert capsys.readouterr() == ("", "")


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("name: x\nmass: [1.0\ninertia: [1, 1, 1]\n", "line 3"),  # unclosed bracket
        ("name: x\n  mass: 1.0\n", "line 2"),  # bad indentation
    ],
)
def test_malformed_yaml_names_file_and_line(tmp_path, capsys, text, line):
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    with pytest.raises(PlatformError) as info:
        Platform.from_yaml(path)
    msg = str(info.value)
    assert str(path) in msg and line in msg and "YAML" in msg, msg
    assert capsys.readouterr() == ("", "")


def test_missing_file_is_platform_error(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(PlatformError, match=r"absent.yaml"):
        Platform.from_yaml(path)


def test_error_types():
    assert issubclass(PlatformError, PnmpcError)
    assert issubclass(PlatformError, ValueError)
    assert pnmpc.PlatformError is PlatformError


def test_import_and_presets_do_not_load_scipy_optimize():
    """#12 "a light import": the presets hover at their minimum-norm forces (numpy alone), so
    neither ``import pnmpc`` nor ``Platform.preset`` pays for ``scipy.optimize`` (0.3 s, 46 MB);
    the bounded solvers of pnmpc.allocation import it only when a problem needs them."""
    import subprocess
    import sys

    code = (
        "import sys, pnmpc\n"
        "for name in ('quad_x', 'hex_tilted'):\n"
        "    pnmpc.Platform.preset(name).hover_thrusts()\n"
        "print(sorted(m for m in sys.modules if m == 'scipy.optimize' or m.startswith('scipy.optimize.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout


def test_platform_module_does_not_import_the_cli_or_agility():
    """The describe-platform text lives in the CLI: the platform layer imports nothing above it."""
    import subprocess
    import sys

    code = "import sys, pnmpc.platform\nprint([m for m in ('pnmpc.cli', 'pnmpc.agility', 'pnmpc._describe') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout


# --------------------------------------------------------------------- one declaration per range (#12)
_QUAD_PROPELLER = dict(
    thrust_coefficient=6.5e-6,
    drag_coefficient=1.1e-7,
    rotor_inertia=1.5e-5,
    speed_min=100.0,
    speed_max=1100.0,
    torque_min=0.0,
    torque_max=0.2,
)


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("thrust_coefficient", 0.0, "must be in [1e-12, 1] N/(rad/s)^2, got 0.0"),
        ("speed_max", float("inf"), "must be a finite number in [1, 100000] rad/s, got inf"),
        ("speed_min", 1200.0, "speed_min (1200.0) must be < speed_max (1100.0), rad/s"),
        ("torque_min", 0.3, "torque_min (0.3) must be < torque_max (0.2), N m"),
    ],
)
def test_propeller_api_and_file_refuse_with_the_same_reason(tmp_path, key, value, expected):
    """The Propeller record checks its fields itself: Python and the platform file give one message."""
    from pnmpc.platform import Propeller

    quad = preset_dict("quad_x")
    assert {k: float(v) for k, v in quad["propeller"].items()} == _QUAD_PROPELLER
    with pytest.raises(PlatformError) as api:
        Propeller(**{**_QUAD_PROPELLER, key: value})
    assert str(api.value) == f"Propeller.{key}: {expected}"
    quad["propeller"][key] = value
    path = write_yaml(tmp_path, quad, "p.yaml")
    with pytest.raises(PlatformError) as file:
        Platform.from_yaml(path)
    assert str(file.value) == f"{path}: key 'propeller.{key}': {expected}"


def test_camera_intrinsics_api_and_file_refuse_with_the_same_reason(tmp_path):
    from pnmpc.errors import CameraConfigError

    with pytest.raises(CameraConfigError) as api:
        pnmpc.CameraIntrinsics(640.5, 480, 500.0, 500.0, 320.0, 240.0)
    assert str(api.value) == "CameraIntrinsics.width: must be a whole number of pixels, got 640.5"
    quad = preset_dict("quad_x")
    quad["sensor"]["intrinsics"] = dict(width=640.5, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
    path = write_yaml(tmp_path, quad, "k.yaml")
    with pytest.raises(PlatformError) as file:
        Platform.from_yaml(path)
    assert str(file.value) == f"{path}: key 'sensor.intrinsics.width': must be a whole number of pixels, got 640.5"


def _leaves(record, path=()):
    """The path (field names; 0 for the first rotor) of every compared leaf of a record tree, from its fields."""
    import dataclasses

    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if not f.compare or value is None:
            continue
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, (*path, f.name))
        elif isinstance(value, tuple):  # the rotors: they are fed alike, the first one is enough
            yield from _leaves(value[0], (*path, f.name, 0))
        else:
            yield (*path, f.name)


def _bumped(value):
    """``value`` changed a little, far inside every range."""
    if isinstance(value, str):
        return value + "x"
    if isinstance(value, (int, np.integer)):
        return -value if abs(value) == 1 else value + 2  # the spin; a pixel count
    return np.asarray(value, float) * (1 + 1e-6) + 1e-9 if isinstance(value, np.ndarray) else value * (1 + 1e-6) + 1e-9


def _edited(record, path):
    import dataclasses

    name, rest = path[0], path[1:]
    value = getattr(record, name)
    if isinstance(value, tuple):  # (name, 0, ...): the first rotor
        return dataclasses.replace(record, **{name: (_edited(value[0], rest[1:]), *value[1:])})
    return dataclasses.replace(record, **{name: _edited(value, rest) if rest else _bumped(value)})


def test_fingerprint_covers_every_field_of_the_records(quad):
    # Every compared field of Platform, Rotor, Propeller, Sensor and CameraIntrinsics
    # changes the key, including the camera intrinsics (keyed since the key is derived).
    paths = list(_leaves(quad))
    names = {".".join(map(str, p)) for p in paths}
    assert {
        "mass",
        "gravity",
        "inertia",
        "name",
        "rotors.0.spin",
        "rotors.0.propeller.rotor_inertia",
        "sensor.fov_half_angle",
        "sensor.intrinsics.fx",
    } <= names, names
    assert "source" not in names
    base = quad.fingerprint()
    for path in paths:
        assert _edited(quad, path).fingerprint() != base, path
    assert quad.fingerprint() == Platform.preset("quad_x").fingerprint()  # and it is deterministic


def test_exponents_without_a_dot_are_numbers_as_in_yaml_1_2():
    """PyYAML (YAML 1.1) reads ``65e-7`` as a string; pnmpc's files read it as the number it is."""
    text = (resources.files("pnmpc") / "presets" / "quad_x.yaml").read_text()
    short = text.replace("6.5e-6", "65e-7").replace("1.1e-7", "11E-8").replace("1.5e-5", "15e-6")
    assert short != text and yaml.safe_load("c: 65e-7") == {"c": "65e-7"}  # what plain PyYAML does
    ours, preset = Platform.from_yaml_text(short, source="short.yaml"), Platform.from_yaml_text(text, source="p.yaml")
    np.testing.assert_allclose(ours.thrust_coefficients, preset.thrust_coefficients, rtol=1e-15)
    np.testing.assert_allclose(ours.drag_coefficients, preset.drag_coefficients, rtol=1e-15)
    assert ours.thrust_coefficients[0] == 6.5e-6
    from pnmpc._yaml_io import load_yaml

    forms = load_yaml("a: 1e5\nb: -2.5E-3\nc: .5e2\nd: +1e3\ne: 1.0e5\nf: '1e5'\ng: e5\nh: 1e5x\ni: 12\n")
    assert forms == {"a": 1e5, "b": -2.5e-3, "c": 50.0, "d": 1e3, "e": 1e5, "f": "1e5", "g": "e5", "h": "1e5x", "i": 12}
    assert type(forms["i"]) is int
    # what YAML 1.1 reads otherwise stays as it was: sexagesimal, hex, infinities, a version, stray dots
    kept = "a: 1:30\nb: 0x1e5\nc: .inf\nd: 1.2.3e4\ne: ._e5\nf: 1e5.0\ng: 2.5\n"
    assert load_yaml(kept) == yaml.safe_load(kept)


@pytest.mark.parametrize(
    "written, hint",
    [
        ("1234", "YAML reads it as an integer: quote it"),
        ("no", "as a boolean: quote it"),
        ("1e5", "YAML reads it as a number: quote it"),
        ("'bad name'", "got 'bad name'"),
    ],
)
def test_a_name_yaml_did_not_read_as_text_says_to_quote_it(written, hint):
    text = (
        (resources.files("pnmpc") / "presets" / "quad_x.yaml").read_text().replace("name: quad_x", f"name: {written}")
    )
    with pytest.raises(PlatformError, match="key 'name'") as info:
        Platform.from_yaml_text(text, source="p.yaml")
    assert hint in str(info.value) and ("quote" in str(info.value)) == (written != "'bad name'")
    Platform.from_yaml_text(text.replace(f"name: {written}", "name: '1234'"), source="p.yaml")  # quoted: fine
