"""Tests of the agility figures (pnmpc.agility), issue 10 item 7.

The reference numbers are worked out by hand for a symmetric X quadrotor
(rotors at ``(+-d, +-d, 0)``, ``d = arm / sqrt(2)``, spins ``+ - + -``):

- roll at hover, body-z force ``m g`` and zero pitch/yaw acceleration: the zero
  pitch and yaw moments force ``f1 = f2`` and ``f3 = f4``, so the LP is over
  ``f_up + f_dn = m g / 2`` and the optimum is ``f_up = min(f_max, m g / 2 -
  f_min)``, ``J_xx alpha = 2 d (f_up - f_dn)``; yaw the same with ``kappa`` in
  place of ``d``;
- horizontal acceleration tilted ``g sqrt((T/W)^2 - 1)``, level 0.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.optimize import linprog

from pnmpc import Platform
from pnmpc.agility import TILT_ANGLE_RAD, Agility, check_scenario, scenario_demand, spin_time
from pnmpc.cli import main
from pnmpc.model import constant_thrust_rate_bounds
from pnmpc.sim import Scenario

G0 = 9.81


def x_quad(
    mass=1.2,
    arm=0.2,
    c_f=8.0e-6,
    c_tau=1.2e-7,
    j_r=3.0e-5,
    w_min=120.0,
    w_max=1000.0,
    tau_max=0.25,
    inertia=(0.011, 0.013, 0.02),
    name="test_x",
) -> Platform:
    """Symmetric X quadrotor (quad_x's rotor order and spins)."""
    d = arm / math.sqrt(2.0)
    return Platform.from_dict(
        {
            "name": name,
            "mass": mass,
            "inertia": list(inertia),
            "propeller": {
                "thrust_coefficient": c_f,
                "drag_coefficient": c_tau,
                "rotor_inertia": j_r,
                "speed_min": w_min,
                "speed_max": w_max,
                "torque_min": 0.0,
                "torque_max": tau_max,
            },
            "rotors": [
                {"position": [sx * d, sy * d, 0.0], "axis": [0, 0, 1], "spin": s}
                for sx, sy, s in ((1, 1, 1), (-1, 1, -1), (-1, -1, 1), (1, -1, -1))
            ],
            "sensor": {"position": [0, 0, -0.05], "rotation_rpy_deg": [180, 0, 0], "fov_half_angle_deg": 40},
        }
    )


def hand_x(mass, arm, c_f, c_tau, w_min, w_max, inertia):
    """The hand figures of x_quad (see the module docstring)."""
    d = arm / math.sqrt(2.0)
    f_min, f_max = c_f * w_min**2, c_f * w_max**2
    half = mass * G0 / 2.0
    f_up = min(f_max, half - f_min)
    f_dn = half - f_up
    kappa = c_tau / c_f
    roll = 2 * d * (f_up - f_dn) / inertia[0]
    pitch = 2 * d * (f_up - f_dn) / inertia[1]
    yaw = 2 * kappa * (f_up - f_dn) / inertia[2]
    tw = 4 * f_max / (mass * G0)
    return np.array([roll, pitch, yaw]), tw


# Two regimes: a light, strong quad whose roll optimum is limited by f_min
# (T/W 2.7), and a heavy one limited by f_max (T/W 1.36).
X_CASES = {
    "light_fmin_limited": dict(
        mass=1.2, arm=0.2, c_f=8.0e-6, c_tau=1.2e-7, w_min=120.0, w_max=1000.0, inertia=(0.011, 0.013, 0.02)
    ),
    "heavy_fmax_limited": dict(
        mass=2.4, arm=0.3, c_f=8.0e-6, c_tau=1.2e-7, w_min=120.0, w_max=1000.0, inertia=(0.03, 0.032, 0.05)
    ),
}


@pytest.mark.parametrize("case", X_CASES, ids=list(X_CASES))
def test_x_quad_matches_hand_figures(case):
    kw = X_CASES[case]
    p = x_quad(**kw)
    ag = Agility.from_platform(p)
    acc, tw = hand_x(**kw)
    assert (kw["mass"] * G0 / 2 - kw["c_f"] * kw["w_min"] ** 2 <= kw["c_f"] * kw["w_max"] ** 2) == (
        case == "light_fmin_limited"
    )  # the two cases are in the regimes their names say
    # LP optimum vs a closed form: only the solver's tolerance (~1e-9) separates them
    assert_allclose(ag.angular_acc_radps2, acc, rtol=1e-7)
    assert_allclose(ag.thrust_to_weight, tw, rtol=1e-9)
    assert_allclose(ag.max_horizontal_acc_tilted_mps2, G0 * math.sqrt(tw**2 - 1), rtol=1e-9)
    assert ag.max_horizontal_acc_level_mps2 == 0.0


def test_x_quad_motor_figures():
    kw = X_CASES["light_fmin_limited"]
    p = x_quad(**kw)
    ag = Agility.from_platform(p)
    w_h = math.sqrt(kw["mass"] * G0 / 4 / kw["c_f"])
    # thrust-rate bounds: the motor model's at hover (one fact in one place) ...
    lo, hi = constant_thrust_rate_bounds(p)
    assert_allclose(ag.gamma_dot_min_nps, lo, rtol=0, atol=0)
    assert_allclose(ag.gamma_dot_max_nps, hi, rtol=0, atol=0)
    # ... which are the formula of docs/formats.md, 2 c_f w (tau - c_tau w^2) / J_r
    j_r, c_tau, c_f = 3.0e-5, kw["c_tau"], kw["c_f"]
    assert_allclose(hi, 2 * c_f * w_h * (0.25 - c_tau * w_h**2) / j_r, rtol=1e-12)
    assert_allclose(lo, 2 * c_f * w_h * (0.0 - c_tau * w_h**2) / j_r, rtol=1e-12)
    assert_allclose(ag.motor_time_constant_s, j_r / (2 * c_tau * w_h), rtol=1e-12)
    # hover -> max thrust at full torque: the closed form against an integration of the ODE
    sol = solve_ivp(
        lambda t, w: [(0.25 - c_tau * w[0] ** 2) / j_r],
        (0.0, 1.0),
        [w_h],
        events=lambda t, w: w[0] - kw["w_max"],
        rtol=1e-10,
        atol=1e-8,
    )
    assert_allclose(ag.ramp_to_max_thrust_s, sol.t_events[0][0], rtol=1e-6)


def test_spin_time_closed_forms_against_integration():
    j_r, c = 2e-5, 1e-7
    cases = [(0.2, 500.0, 1300.0), (0.2, 1600.0, 1450.0), (0.0, 800.0, 150.0), (-0.02, 800.0, 150.0)]
    for tau, w0, w1 in cases:
        sol = solve_ivp(
            lambda t, w, tau=tau: [(tau - c * w[0] ** 2) / j_r],
            (0.0, 50.0),
            [w0],
            events=lambda t, w, w1=w1: w[0] - w1,
            rtol=1e-11,
            atol=1e-9,
        )
        assert_allclose(spin_time(j_r, c, tau, w0, w1), sol.t_events[0][0], rtol=1e-6), (tau, w0, w1)
    # the steady state sqrt(tau / c) = 1414 rad/s is never reached, nor passed; zero torque never spins up
    assert spin_time(j_r, c, 0.2, 500.0, math.sqrt(0.2 / c)) == math.inf
    assert spin_time(j_r, c, 0.2, 500.0, 1500.0) == math.inf
    assert spin_time(j_r, c, 0.0, 500.0, 600.0) == math.inf
    assert spin_time(j_r, c, 0.2, 500.0, 500.0) == 0.0


def test_torque_limited_rotor_never_reaches_max_thrust():
    # tau_max = c_tau w_max^2 exactly: thrust_max is the steady state of tau_max
    p = x_quad(tau_max=1.2e-7 * 1000.0**2 * 0.9)
    ag = Agility.from_platform(p)
    assert np.all(np.isinf(ag.ramp_to_max_thrust_s))
    assert math.isfinite(ag.tilt_time_s)  # a partial tilt target is still reachable


def test_tilt_time_is_bang_bang_plus_ramp():
    kw = X_CASES["light_fmin_limited"]
    ag = Agility.from_platform(x_quad(**kw))
    bang_bang = 2 * math.sqrt(TILT_ANGLE_RAD / ag.angular_acc_radps2[0])
    assert ag.tilt_time_s > bang_bang
    # near-instant motors: the estimate tends to the rigid-body bang-bang time at full acceleration
    fast = Agility.from_platform(x_quad(j_r=1e-9, **kw))
    assert_allclose(fast.tilt_time_s, bang_bang, rtol=1e-2)
    # heavier rotors take longer
    slow = Agility.from_platform(x_quad(j_r=1e-4, **kw))
    assert slow.tilt_time_s > ag.tilt_time_s > fast.tilt_time_s


def test_quad_x_preset_figures():
    p = Platform.preset("quad_x")
    ag = Agility.from_platform(p)
    acc, tw = hand_x(
        mass=1.0,
        arm=0.12 * math.sqrt(2),
        c_f=6.5e-6,
        c_tau=1.1e-7,
        w_min=100.0,
        w_max=1100.0,
        inertia=(0.0082, 0.0082, 0.0149),
    )
    assert_allclose(ag.angular_acc_radps2, acc, rtol=1e-7)
    assert_allclose(ag.max_horizontal_acc_tilted_mps2, G0 * math.sqrt(tw**2 - 1), rtol=1e-9)
    assert ag.max_horizontal_acc_level_mps2 == 0.0
    # the scenario's marker (peak 8.6 m/s^2) is well within the 29.9 m/s^2 of quad_x
    assert 25.0 < ag.max_horizontal_acc_tilted_mps2 < 35.0


def _support_max(a_eq, b_eq, out, lo, hi, directions):
    """Largest ``d . (out gamma)`` over the directions, each an LP (a lower bound of the max norm)."""
    best = 0.0
    for d in directions:
        res = linprog(-(d @ out), A_eq=a_eq, b_eq=b_eq, bounds=list(zip(lo, hi)), method="highs")
        assert res.success
        best = max(best, -res.fun)
    return best


def test_hex_is_fully_actuated_and_the_vertex_search_matches_sampled_lps():
    hex_ = Platform.preset("hex_tilted")
    ag = Agility.from_platform(hex_)
    assert hex_.allocation_rank() == 6
    assert ag.max_horizontal_acc_level_mps2 > 1.0
    assert ag.max_horizontal_acc_tilted_mps2 >= G0 * math.sqrt(hex_.thrust_to_weight() ** 2 - 1) - 1e-9
    G = hex_.allocation_matrix()
    lo, hi = hex_.thrust_bounds
    # level: 72 horizontal directions; the exact maximum is at least every sampled one and
    # within the sampling error (1 - cos(2.5 deg) = 1e-3) of the best
    angles = np.radians(np.arange(0.0, 360.0, 5.0))
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    sampled = _support_max(G[2:6], [hex_.weight, 0, 0, 0], G[0:2], lo, hi, dirs) / hex_.mass
    assert sampled <= ag.max_horizontal_acc_level_mps2 * (1 + 1e-9)
    assert sampled >= ag.max_horizontal_acc_level_mps2 * (1 - 1e-3)
    # tilted: |F| max at zero moment, sampled over directions near +z (where it peaks)
    rng = np.random.default_rng(0)
    d3 = rng.normal(size=(150, 3)) * [0.3, 0.3, 1.0]
    d3 = np.vstack([[0, 0, 1.0], d3 / np.linalg.norm(d3, axis=1, keepdims=True)])
    f_max = _support_max(G[3:6], [0, 0, 0], G[0:3], lo, hi, d3)
    sampled_t = math.sqrt(f_max**2 - hex_.weight**2) / hex_.mass
    assert sampled_t <= ag.max_horizontal_acc_tilted_mps2 * (1 + 1e-9)
    assert sampled_t >= ag.max_horizontal_acc_tilted_mps2 * (1 - 1e-2)


def test_hex_angular_accelerations_against_lp_bound():
    hex_ = Platform.preset("hex_tilted")
    ag = Agility.from_platform(hex_)
    assert np.all(ag.angular_acc_radps2 > 10.0)
    # relaxing the constraints (no zero-acceleration on the other axes) can only give more
    G = hex_.allocation_matrix()
    lo, hi = hex_.thrust_bounds
    ang = np.linalg.solve(hex_.inertia, G[3:6])
    for k in range(3):
        res = linprog(-ang[k], A_eq=G[2:3], b_eq=[hex_.weight], bounds=list(zip(lo, hi)), method="highs")
        assert -res.fun >= ag.angular_acc_radps2[k] - 1e-9


# --------------------------------------------------------------------- scenarios


def weak_quad_x(tw=1.3) -> Platform:
    """quad_x with speed_max lowered to give thrust-to-weight ``tw``."""
    data = yaml.safe_load((resources.files("pnmpc") / "presets" / "quad_x.yaml").read_text())
    data["name"] = "weak_quad"
    data["propeller"]["speed_max"] = math.sqrt(tw * 1.0 * G0 / 4 / data["propeller"]["thrust_coefficient"])
    return Platform.from_dict(data)


def test_weak_platform_thrust_to_weight():
    p = weak_quad_x()
    assert_allclose(p.thrust_to_weight(), 1.3, rtol=1e-9)
    assert_allclose(Agility.from_platform(p).max_horizontal_acc_tilted_mps2, G0 * math.sqrt(1.3**2 - 1), rtol=1e-9)


def test_increasing_speed_demand_is_the_analytic_peak():
    scenario = Scenario.load("increasing-speed")
    demand = scenario_demand(scenario)
    # s = L (1 - cos phi) / 2, phi' = 2 v / L:  s'' = cos(phi) 2 v^2 / L + sin(phi) v'
    m = scenario.features[0]
    t = np.linspace(0.0, scenario.duration_s, 400001)
    v = m.speed_envelope(t)
    phase = 2.0 / m.length_m * m._distance_integral(t)
    acc = np.cos(phase) * 2 * v**2 / m.length_m + np.sin(phase) * (m.speed_end_mps - m.speed_start_mps) / m.ramp_time_s
    assert demand.shape == (1,)
    assert_allclose(demand[0], np.max(np.abs(acc)), rtol=1e-4)  # finite differences at 1 ms
    assert 8.0 < demand[0] < 9.0 + 1e-9  # about 2 v^2 / L = 9 m/s^2 at the 3 m/s turn-arounds


def test_increasing_speed_on_quad_x_does_not_warn():
    assert check_scenario(Scenario.load("increasing-speed")) is None


def test_increasing_speed_on_a_weak_platform_warns():
    scenario = Scenario.load("increasing-speed").with_overrides(platform=weak_quad_x())
    message = check_scenario(scenario)
    assert message is not None and "\n" not in message
    assert "weak_quad" in message and "increasing-speed" in message
    assert "8.58 m/s^2" in message and "8.15 m/s^2" in message


def test_slow_scenario_on_a_weak_platform_does_not_warn():
    # the first 5 s: peak speed 0.98 m/s, about 1 m/s^2
    scenario = Scenario.load("increasing-speed").with_overrides(platform=weak_quad_x(), duration=5.0)
    assert scenario_demand(scenario)[0] < 1.5
    assert check_scenario(scenario) is None


def test_hover_reference_does_not_warn():
    # circle-hover's marker accelerates at 11 m/s^2, but the vehicle holds a point
    scenario = Scenario.load("circle-hover").with_overrides(platform=weak_quad_x())
    assert scenario_demand(scenario)[0] > 10.0
    assert check_scenario(scenario) is None


def test_simulate_prints_the_warning_before_running(capsys, monkeypatch, tmp_path):
    import pnmpc.sim

    def no_run(*args, **kwargs):  # stop before the closed loop: only the warning is under test
        raise KeyboardInterrupt

    monkeypatch.setattr(pnmpc.sim, "simulate", no_run)
    weak = tmp_path / "weak.yaml"
    data = yaml.safe_load((resources.files("pnmpc") / "presets" / "quad_x.yaml").read_text())
    data["name"] = "weak_quad"
    data["propeller"]["speed_max"] = 700.0
    weak.write_text(yaml.safe_dump(data))
    code = main(["simulate", "increasing-speed", "--platform", str(weak), "--out", str(tmp_path / "run"), "--quiet"])
    _, err = capsys.readouterr()
    assert code == 130
    warnings = [line for line in err.splitlines() if line.startswith("pnmpc: warning: ")]
    assert len(warnings) == 1 and "weak_quad" in warnings[0]
    code = main(["simulate", "increasing-speed", "--out", str(tmp_path / "run2"), "--quiet"])
    _, err = capsys.readouterr()
    assert "warning" not in err


def test_platform_show_prints_the_agility_block(capsys):
    assert main(["platform", "show", "quad_x"]) == 0
    out = capsys.readouterr().out
    block = out[out.index("agility") :]
    for fragment in (
        "thrust rate at hover",
        "motor time constant",
        "roll 139.8",
        "time to tilt 30 deg",
        "29.89 m/s^2 tilted, 0 m/s^2 level",
    ):
        assert fragment in block
