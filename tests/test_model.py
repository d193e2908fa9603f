"""Tests of the symbolic multirotor model (pnmpc.model), issue 2.

Everything is checked against docs/formats.md written out by hand here:
``x = [p, v, eta, omega, gamma, c_beta]``, ``R_WB = Rz Ry Rx``,
``eta_dot = T(eta) omega``, eq. 5-6 for the body, ``gamma_dot = u`` and the
perception cosine ``c_beta = (R_WB z_S) . d / |d|``.
"""

from __future__ import annotations

import math
from importlib import resources

import casadi as ca
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

import pnmpc
from pnmpc import Platform, StateLayout, build_model, c_beta_from_pose, output_map, state_derivative
from pnmpc.model import rk4_step

G0 = 9.81


# --------------------------------------------------------------------- helpers
def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def r_wb(eta):
    return rz(eta[2]) @ ry(eta[1]) @ rx(eta[0])


def t_matrix(eta):
    """T(eta) of docs/formats.md, eta_dot = T omega."""
    ph, th = eta[0], eta[1]
    return np.array(
        [
            [1, math.sin(ph) * math.tan(th), math.cos(ph) * math.tan(th)],
            [0, math.cos(ph), -math.sin(ph)],
            [0, math.sin(ph) / math.cos(th), math.cos(ph) / math.cos(th)],
        ]
    )


def c_beta_ref(platform, p, eta, M):
    """Algebraic c_beta straight from docs/formats.md."""
    R = r_wb(eta)
    s = platform.sensor
    d = M - (p + R @ s.position)
    return float((R @ s.optical_axis) @ d / np.linalg.norm(d))


def make_state(platform, p=None, v=None, eta=None, omega=None, gamma=None, c_beta=()):
    n = platform.n_rotors
    parts = [
        np.zeros(3) if p is None else p,
        np.zeros(3) if v is None else v,
        np.zeros(3) if eta is None else eta,
        np.zeros(3) if omega is None else omega,
        np.zeros(n) if gamma is None else gamma,
        np.asarray(c_beta, float),
    ]
    return np.concatenate([np.asarray(a, float).ravel() for a in parts])


def preset_dict(name):
    return yaml.safe_load((resources.files("pnmpc") / "presets" / f"{name}.yaml").read_text())


QUAD = Platform.preset("quad_x")
HEX = Platform.preset("hex_tilted")
PRESETS = {"quad_x": QUAD, "hex_tilted": HEX}


def _skewed_sensor_platform():
    """hex_tilted with a sensor offset sideways and mounted at an odd angle, so
    that every term of c_beta_dot (omega x r_S, omega x z_S) matters."""
    d = preset_dict("hex_tilted")
    d["name"] = "hex_skewed_sensor"
    d["sensor"]["position"] = [0.07, -0.04, -0.09]
    d["sensor"]["rotation_rpy_deg"] = [160, 25, -35]
    return Platform.from_dict(d)


SKEWED = _skewed_sensor_platform()


def random_state(platform, rng, n_features):
    lo, hi = platform.thrust_bounds
    return make_state(
        platform,
        p=rng.uniform(-2, 2, 3),
        v=rng.uniform(-2, 2, 3),
        eta=rng.uniform([-0.8, -0.8, -math.pi], [0.8, 0.8, math.pi]),
        omega=rng.uniform(-2, 2, 3),
        gamma=rng.uniform(lo, hi),
        c_beta=rng.uniform(0.5, 1.0, n_features),
    )


def random_features(rng, n_features):
    """Features [M, M_dot] on the ground around the origin, moving slowly."""
    M = np.column_stack(
        [rng.uniform(-3, 3, n_features), rng.uniform(-3, 3, n_features), rng.uniform(-6, -4, n_features)]
    )
    return np.hstack([M, rng.uniform(-1, 1, (n_features, 3))])


# --------------------------------------------------------------------- layout
@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("P", [0, 1, 2])
def test_state_layout_matches_conventions(n, P):
    lay = StateLayout(n, P)
    idx = np.arange(12 + n + P)
    assert lay.nx == 12 + n + P and lay.nu == n
    assert list(idx[lay.p]) == [0, 1, 2]
    assert list(idx[lay.v]) == [3, 4, 5]
    assert list(idx[lay.eta]) == [6, 7, 8]
    assert list(idx[lay.omega]) == [9, 10, 11]
    assert list(idx[lay.gamma]) == list(range(12, 12 + n))
    assert list(idx[lay.c_beta]) == list(range(12 + n, 12 + n + P))
    # the blocks tile the state exactly once
    cover = np.concatenate([idx[s] for s in (lay.p, lay.v, lay.eta, lay.omega, lay.gamma, lay.c_beta)])
    assert list(cover) == list(idx)


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_build_model_dimensions(name):
    p = PRESETS[name]
    m = build_model(p, 2)
    assert m.x.shape == (12 + p.n_rotors + 2, 1)
    assert m.u.shape == (p.n_rotors, 1)
    assert m.features.shape == (12, 1)
    assert m.x_dot.shape == m.x.shape
    assert m.y.shape == (20, 1)


# --------------------------------------------------------------------- body dynamics
@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
@pytest.mark.parametrize("P", [0, 1])
def test_hover_is_an_equilibrium(name, P):
    plat = PRESETS[name]
    v = np.array([0.3, -0.2, 0.1])
    p = np.array([1.0, -2.0, 3.0])
    feats = np.array([[0.5, 0.5, 0.0, 0.0, 0.0, 0.0]])[:P]
    cb = [c_beta_ref(plat, p, np.zeros(3), f[:3]) for f in feats]
    x = make_state(plat, p=p, v=v, gamma=plat.hover_thrusts(), c_beta=cb)
    xd = state_derivative(plat, x, np.zeros(plat.n_rotors), feats.reshape(P, 6))
    lay = StateLayout(plat.n_rotors, P)
    # v_dot = G[0:3] gamma / m - g z and omega_dot = J^-1 G[3:6] gamma: exact
    # cancellation of O(10) terms, so rounding (~1e-14) only; 1e-9 as the issue asks.
    assert_allclose(xd[lay.v], 0.0, atol=1e-9)
    assert_allclose(xd[lay.omega], 0.0, atol=1e-9)
    assert_allclose(xd[lay.p], v, rtol=1e-15)  # p_dot = v, a copy
    assert_allclose(xd[lay.eta], 0.0, atol=1e-15)  # omega = 0
    assert_allclose(xd[lay.gamma], 0.0, atol=1e-15)  # u = 0


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_free_fall(name):
    plat = PRESETS[name]
    rng = np.random.default_rng(1)
    x = make_state(plat, v=[1.0, 2.0, -3.0], eta=rng.uniform(-0.5, 0.5, 3), omega=np.zeros(3))
    xd = state_derivative(plat, x, np.zeros(plat.n_rotors), np.zeros((0, 6)))
    assert_allclose(xd[3:6], [0.0, 0.0, -G0], rtol=0, atol=1e-14)  # no thrust: gravity only
    assert_allclose(xd[9:12], 0.0, atol=1e-14)


@pytest.mark.parametrize("phi", [0.3, -0.7])
def test_rolled_quad_acceleration(phi):
    F = 12.0  # N, total collinear thrust, split equally (zero moment for quad_x)
    gamma = np.full(4, F / 4)
    x = make_state(QUAD, eta=[phi, 0.0, 0.0], gamma=gamma)
    xd = state_derivative(QUAD, x, np.zeros(4), np.zeros((0, 6)))
    # R_WB [0, 0, F/m] - g z = [0, -sin(phi) F/m, cos(phi) F/m - g], m = 1 kg
    expected = np.array([0.0, -math.sin(phi) * F, math.cos(phi) * F - G0])
    assert_allclose(xd[3:6], expected, rtol=1e-13, atol=1e-13)  # closed form, rounding only
    assert_allclose(xd[9:12], 0.0, atol=1e-13)


def test_general_attitude_acceleration_and_gyroscopic_term():
    rng = np.random.default_rng(3)
    plat = HEX
    lo, hi = plat.thrust_bounds
    eta = np.array([0.4, -0.3, 2.0])
    omega = np.array([1.5, -0.7, 2.5])
    gamma = rng.uniform(lo, hi)
    x = make_state(plat, eta=eta, omega=omega, gamma=gamma)
    xd = state_derivative(plat, x, np.zeros(6), np.zeros((0, 6)))
    G = plat.allocation_matrix()
    J = np.diag([0.04, 0.04, 0.07])
    acc = r_wb(eta) @ G[0:3] @ gamma / 2.0 - [0, 0, G0]
    wdot = np.linalg.solve(J, G[3:6] @ gamma - np.cross(omega, J @ omega))
    # eq. 5-6 written out independently; rounding only (values O(10-100))
    assert_allclose(xd[3:6], acc, rtol=1e-12, atol=1e-12)
    assert_allclose(xd[9:12], wdot, rtol=1e-12, atol=1e-11)


@settings(max_examples=30, deadline=None)
@given(
    eta=st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-math.pi, math.pi)),
    omega=st.tuples(*[st.floats(-5, 5)] * 3),
    u=st.tuples(*[st.floats(-100, 100)] * 4),
)
def test_euler_rates_and_actuator(eta, omega, u):
    x = make_state(QUAD, eta=eta, omega=omega, gamma=np.full(4, 2.0))
    xd = state_derivative(QUAD, x, np.array(u), np.zeros((0, 6)))
    # |T| <= 1/cos(1.2) = 2.8, |omega| <= 5: values <= ~30; rounding only
    assert_allclose(xd[6:9], t_matrix(eta) @ np.array(omega), rtol=1e-12, atol=1e-12)
    assert_allclose(xd[12:16], u, rtol=0, atol=0)  # gamma_dot = u exactly


# --------------------------------------------------------------------- perception
def test_c_beta_down_camera_directly_above_is_one():
    p = np.array([1.0, 2.0, 3.0])
    x = make_state(QUAD, p=p, c_beta=[0.0])
    feat = np.array([[1.0, 2.0, 0.0, 0.0, 0.0, 0.0]])
    # bearing and optical axis are both exactly -z: cos = 1 up to rounding
    assert_allclose(c_beta_from_pose(QUAD, x, feat), [1.0], rtol=1e-14)


@pytest.mark.parametrize("d", [0.5, 2.0, 7.0])
def test_c_beta_horizontal_offset(d):
    h = 3.0
    x = make_state(QUAD, p=[1.0, 2.0, h], c_beta=[0.0])
    feat = np.array([[1.0 + d, 2.0, 0.0, 0.0, 0.0, 0.0]])
    hp = h - 0.05  # quad_x sensor sits 0.05 m below O_B
    assert_allclose(c_beta_from_pose(QUAD, x, feat), [hp / math.hypot(hp, d)], rtol=1e-13)


@pytest.mark.parametrize("d", [0.5, -1.5])
def test_c_beta_horizontal_offset_with_lateral_sensor_offset(d):
    data = preset_dict("quad_x")
    data["sensor"]["position"] = [0.1, 0.0, -0.05]
    plat = Platform.from_dict(data)
    h = 2.0
    x = make_state(plat, p=[0.0, 0.0, h], c_beta=[0.0])
    feat = np.array([[d, 0.0, 0.0, 0.0, 0.0, 0.0]])
    hp, dp = h - 0.05, d - 0.1  # the sensor is at (0.1, 0, h - 0.05) in W
    assert_allclose(c_beta_from_pose(plat, x, feat), [hp / math.hypot(hp, dp)], rtol=1e-13)


def test_c_beta_from_pose_general():
    rng = np.random.default_rng(11)
    for _ in range(5):
        x = random_state(SKEWED, rng, 2)
        feats = random_features(rng, 2)
        eta = x[6:9]
        ref = [c_beta_ref(SKEWED, x[0:3], eta, f[:3]) for f in feats]
        assert_allclose(c_beta_from_pose(SKEWED, x, feats), ref, rtol=1e-13, atol=1e-14)


class _Trajectory:
    """Cubic polynomials for p, eta and two features; omega = T(eta)^-1 eta_dot."""

    def __init__(self, rng):
        self.cp = rng.uniform(-1, 1, (4, 3))
        self.ce = rng.uniform(-0.3, 0.3, (4, 3))
        self.cm = rng.uniform(-1, 1, (2, 4, 3))
        self.cp[0, 2] = 4.0  # fly ~4 m above the features
        self.cm[:, 0, 2] = 0.0

    @staticmethod
    def _poly(c, t):
        return c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3

    @staticmethod
    def _dpoly(c, t):
        return c[1] + 2 * c[2] * t + 3 * c[3] * t**2

    def state(self, platform, t):
        eta = self._poly(self.ce, t)
        eta_dot = self._dpoly(self.ce, t)
        omega = np.linalg.solve(t_matrix(eta), eta_dot)
        x = make_state(
            platform,
            p=self._poly(self.cp, t),
            v=self._dpoly(self.cp, t),
            eta=eta,
            omega=omega,
            gamma=np.full(platform.n_rotors, 3.0),
            c_beta=[0.0, 0.0],
        )
        feats = np.array([np.concatenate([self._poly(c, t), self._dpoly(c, t)]) for c in self.cm])
        return x, feats


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("platform", [QUAD, SKEWED], ids=["quad_x", "skewed_sensor"])
def test_c_beta_dot_matches_finite_difference(platform, seed):
    traj = _Trajectory(np.random.default_rng(seed))
    n = platform.n_rotors
    h = 1e-4  # s
    for t in (0.0, 0.37, 0.8, 1.3):
        x, feats = traj.state(platform, t)
        xd = state_derivative(platform, x, np.zeros(n), feats)
        xp, fp = traj.state(platform, t + h)
        xm, fm = traj.state(platform, t - h)
        fd = (c_beta_from_pose(platform, xp, fp) - c_beta_from_pose(platform, xm, fm)) / (2 * h)
        # central difference: truncation h^2/6 |c'''| ~ 1e-9, rounding eps/h ~ 1e-12;
        # |c_beta_dot| is O(0.1-1), so rtol 1e-5 plus atol 1e-8 is generous yet would
        # catch a missing or wrong-signed term (O(0.01) at least).
        assert_allclose(xd[12 + n :], fd, rtol=1e-5, atol=1e-8)


# --------------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("platform", [QUAD, SKEWED], ids=["quad_x", "skewed_sensor"])
def test_symbolic_jacobians_match_finite_differences(platform):
    P = 2
    model = build_model(platform, P)
    jac = ca.Function(
        "jacobians",
        [model.x, model.u, model.features],
        [ca.jacobian(model.x_dot, model.x), ca.jacobian(model.x_dot, model.u)],
    )
    rng = np.random.default_rng(5)
    n = platform.n_rotors
    for _ in range(3):
        x = random_state(platform, rng, P)
        u = rng.uniform(-50, 50, n)
        feats = random_features(rng, P)
        A, B = (np.array(m) for m in jac(x, u, feats.ravel()))
        assert A.shape == (x.size, x.size) and B.shape == (x.size, n)
        h = 1e-6
        A_fd = np.empty_like(A)
        for k in range(x.size):
            e = np.zeros(x.size)
            e[k] = h
            A_fd[:, k] = (state_derivative(platform, x + e, u, feats) - state_derivative(platform, x - e, u, feats)) / (
                2 * h
            )
        B_fd = np.empty_like(B)
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            B_fd[:, k] = (state_derivative(platform, x, u + e, feats) - state_derivative(platform, x, u - e, feats)) / (
                2 * h
            )
        # step 1e-6: truncation h^2/6 |f'''| <= 1e-12 * O(100), rounding
        # eps |f| / h <= 2e-16 * 100 / 1e-6 = 2e-8, with |f| <= ~100 (omega_dot).
        # atol 1e-6 is 50x the rounding bound; a wrong entry is off by >= 1e-3.
        assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6)
        assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6)
        # the actuator block: d gamma_dot / d u = I, exactly
        assert_allclose(B[12 : 12 + n], np.eye(n), atol=0)


# --------------------------------------------------------------------- integration
def _rk4_case(platform, seed=9):
    P = 2
    rng = np.random.default_rng(seed)
    n = platform.n_rotors
    lo, hi = platform.thrust_bounds
    x0 = random_state(platform, rng, P)
    x0[12 : 12 + n] = rng.uniform(lo + 1.0, hi - 1.0)  # stay inside the box over dt
    feats = random_features(rng, P)
    feats[:, 3:] = rng.uniform(-2, 2, (P, 3))  # features move at up to 2 m/s
    x0[12 + n :] = c_beta_from_pose(platform, x0, feats)
    u = rng.uniform(-40, 40, n)
    return build_model(platform, P), x0, u, feats


def _rk4_error(platform, model, x0, u, feats, dt):
    step = ca.Function("step", [model.x, model.u, model.features], [rk4_step(model, dt)])

    def rhs(t, x):
        moved = feats.copy()
        moved[:, :3] += t * feats[:, 3:]  # constant feature velocity
        return state_derivative(platform, x, u, moved)

    ref = solve_ivp(rhs, (0.0, dt), x0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    got = np.array(step(x0, u, feats.ravel())).ravel()
    return got, ref


@pytest.mark.parametrize("platform", [QUAD, SKEWED], ids=["quad_x", "skewed_sensor"])
def test_rk4_step_matches_fine_integration(platform):
    model, x0, u, feats = _rk4_case(platform)
    n, dt = platform.n_rotors, 0.01
    got, ref = _rk4_error(platform, model, x0, u, feats, dt)
    # This state is aggressive (random thrusts in the whole box, |u| <= 40 N/s:
    # |omega_dot| ~ 50 rad/s^2 on quad_x).  The measured RK4 local error is ~5e-8 at
    # dt = 0.01 s (1.6e-6 at 0.02 s, i.e. O(dt^5)); 1e-6 leaves a factor 20 yet is
    # far below the O(dt^2) ~ 1e-4 error of a scheme that froze the features or
    # dropped a stage.
    assert_allclose(got, ref, rtol=0, atol=1e-6)
    # and the perception state stays consistent with the pose at t = dt
    moved = feats.copy()
    moved[:, :3] += dt * feats[:, 3:]
    assert_allclose(got[12 + n :], c_beta_from_pose(platform, got, moved), atol=1e-6)


def test_rk4_step_is_fourth_order():
    model, x0, u, feats = _rk4_case(QUAD)
    errs = []
    for dt in (0.02, 0.01):
        got, ref = _rk4_error(QUAD, model, x0, u, feats, dt)
        errs.append(np.abs(got - ref).max())
    # local error O(dt^5): halving dt divides it by ~32 (measured 32); [20, 45]
    # accepts the asymptotic regime, rejects a 3rd-order (16) or 5th-order (64) scheme.
    assert 20.0 < errs[0] / errs[1] < 45.0, errs


# --------------------------------------------------------------------- output map
@pytest.mark.parametrize("platform", [QUAD, HEX], ids=["quad_x", "hex_tilted"])
def test_output_map(platform):
    P = 2
    rng = np.random.default_rng(13)
    x = random_state(platform, rng, P)
    x[-P:] = [0.3, 0.9]  # the output takes c_beta from the state, not from the pose
    u = rng.uniform(-20, 20, platform.n_rotors)
    feats = random_features(rng, P)
    y = output_map(platform, x, u, feats)
    xd = state_derivative(platform, x, u, feats)
    assert y.shape == (18 + P,)
    # copies and the same expressions: equality up to rounding only
    assert_allclose(y[0:12], x[0:12], rtol=0, atol=0)
    assert_allclose(y[12:15], xd[3:6], rtol=1e-14, atol=1e-14)
    assert_allclose(y[15:18], xd[9:12], rtol=1e-14, atol=1e-13)
    assert_allclose(y[18:], [0.3, 0.9], rtol=0, atol=0)


def test_public_names():
    assert pnmpc.state_derivative is state_derivative
    assert pnmpc.build_model is build_model
    assert pnmpc.StateLayout is StateLayout


# --------------------------------------------------------------------- motor model and weight law, numeric
def test_numeric_motor_model_broadcasts_and_inverts():
    """The array wrappers evaluate the one symbolic motor model row by row, (K, n) in, (K, n) out."""
    from pnmpc.model import motor_torque_values, thrust_rate_bounds, thrust_rate_values

    p = Platform.preset("hex_tilted")
    lo, hi = p.thrust_bounds
    rng = np.random.default_rng(3)
    gamma = lo + rng.uniform(0, 1, (5, p.n_rotors)) * (hi - lo)
    u = rng.uniform(-300, 300, (5, p.n_rotors))
    tau = motor_torque_values(p, gamma, u)
    w = np.sqrt(gamma / p.thrust_coefficients)
    # docs/formats.md: tau_m = J_r u / (2 c_f w) + c_tau w^2, rounding only
    assert_allclose(
        tau, p.rotor_inertias * u / (2 * p.thrust_coefficients * w) + p.drag_coefficients * w**2, rtol=1e-12
    )
    assert_allclose(thrust_rate_values(p, gamma, tau), u, rtol=1e-12, atol=1e-9)
    u_lo, u_hi = thrust_rate_bounds(p, gamma)
    t_lo, t_hi = p.torque_bounds
    assert_allclose(u_lo, thrust_rate_values(p, gamma, np.broadcast_to(t_lo, gamma.shape)), rtol=0, atol=0)
    assert_allclose(u_hi[2], thrust_rate_values(p, gamma[2], t_hi), rtol=0, atol=0)
    assert np.all(u_lo < 0) and np.all(u_hi > 0)


def test_c_beta_weight_law_is_piecewise_linear():
    """Eq. 12 / Fig. 2: high up to c_high, low from c_low, the straight line between (one definition)."""
    from pnmpc.options import CBetaWeightLaw
    from pnmpc.weights import c_beta_weight_values

    law = CBetaWeightLaw(low=2.0, high=400.0, high_until_fraction=0.3, low_from_fraction=0.8)
    cos_alpha = 0.6
    c_high, c_low = 0.6 + 0.3 * 0.4, 0.6 + 0.8 * 0.4
    cb = np.array([[0.0, 0.6, c_high], [c_low, 0.99, 1.0]])
    assert_allclose(c_beta_weight_values(law, cos_alpha, cb), [[400, 400, 400], [2, 2, 2]], rtol=0, atol=1e-12)
    mid = np.array([c_high + 0.25 * (c_low - c_high), 0.5 * (c_high + c_low)])
    assert_allclose(law(mid, cos_alpha), [400 - 0.25 * 398, 201.0], rtol=1e-12)
    assert c_beta_weight_values(law, cos_alpha, np.zeros((0, 3))).shape == (0, 3)
