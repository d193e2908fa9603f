"""Tests of the motor-torque-level plant (pnmpc.sim.plant).

Tolerances: the plant integrates with classic RK4 at 1 ms, so equilibria and
polynomial trajectories (free fall, constant force) are exact to round-off
(1e-9); smooth nonlinear ones (the rotor ODE, drag) match a tight-tolerance
reference solution to 1e-6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from pnmpc import Platform, state_derivative
from pnmpc.sim.plant import EstimateNoise, Gust, Plant, PlantDisturbances

PERIOD = 0.005  # s, the 200 Hz control period of the scenarios


def hover_torque(platform: Platform, plant: Plant) -> np.ndarray:
    return platform.drag_coefficients * plant.rotor_speeds**2


# --------------------------------------------------------------------- equilibrium
@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_hover_is_an_equilibrium_for_one_second(name):
    platform = Platform.preset(name)
    plant = Plant(platform, PERIOD)
    plant.reset([0.3, -0.2, 1.5])
    assert_allclose(plant.thrusts, platform.hover_thrusts(), rtol=1e-12)
    start = plant.body
    tau = hover_torque(platform, plant)
    for _ in range(200):
        plant.step(tau)
    assert plant.t == pytest.approx(1.0, abs=1e-12)
    assert_allclose(plant.body, start, atol=1e-9)
    assert_allclose(plant.rotor_speeds, platform.speed_from_thrust(platform.hover_thrusts()), atol=1e-9)


def test_substeps_are_at_most_one_millisecond(quad):
    assert Plant(quad, 0.005).n_substeps == 5
    plant = Plant(quad, 1 / 60, substep_s=1e-3)
    assert plant.substep_s <= 1e-3 and plant.n_substeps * plant.substep_s == pytest.approx(1 / 60)


# --------------------------------------------------------------------- rotor dynamics
def test_rotor_speed_step_response_matches_the_motor_ode(quad):
    # J_r w_dot = tau - c_tau w^2 from w0 with a constant torque; closed form
    # w(t) = w_ss tanh(a t + atanh(w0 / w_ss)), w_ss = sqrt(tau / c_tau), a = sqrt(tau c_tau) / J_r.
    plant = Plant(quad, PERIOD)
    w0 = np.array([300.0, 400.0, 500.0, 600.0])
    plant.reset([0, 0, 1.0], rotor_speeds=w0)
    tau = np.array([0.05, 0.08, 0.1, 0.12])  # N m, within [0, 0.2]; w_ss = 674..1044 < w_max
    c_tau, J_r = quad.drag_coefficients, quad.rotor_inertias
    times, speeds = [], []
    for _ in range(100):  # 0.5 s, several time constants J_r / (2 c_tau w) ~ 0.1 s
        plant.step(tau)
        times.append(plant.t)
        speeds.append(plant.rotor_speeds)
    times, speeds = np.array(times), np.array(speeds)
    ref = solve_ivp(
        lambda t, w: (tau - c_tau * w**2) / J_r,
        (0.0, times[-1]),
        w0,
        t_eval=times,
        rtol=1e-12,
        atol=1e-10,
        method="DOP853",
    )
    assert_allclose(speeds, ref.y.T, atol=1e-6)
    w_ss = np.sqrt(tau / c_tau)
    a = np.sqrt(tau * c_tau) / J_r
    closed = w_ss * np.tanh(a * times[:, None] + np.arctanh(w0 / w_ss))
    assert_allclose(speeds, closed, atol=1e-6)
    # the forces follow gamma = c_f w^2
    assert_allclose(plant.thrusts, quad.thrust_coefficients * speeds[-1] ** 2, rtol=1e-12)


def test_torque_commands_saturate_at_the_motor_limits(quad):
    plant = Plant(quad, PERIOD)
    plant.reset([0, 0, 1.0])
    lo, hi = quad.torque_bounds
    step = plant.step(np.array([1.0, -0.5, 0.1, 0.25]))
    assert_allclose(step.applied_torque, [hi[0], lo[1], 0.1, hi[3]])
    assert step.saturated.tolist() == [True, True, False, True]


def test_rotor_speeds_stay_within_their_limits(quad):
    w_lo, w_hi = quad.speed_bounds
    plant = Plant(quad, PERIOD)
    plant.reset([0, 0, 100.0])
    # tau_max would settle at sqrt(0.2 / 1.1e-7) = 1348 rad/s > w_max = 1100 rad/s
    for _ in range(400):
        plant.step(np.full(4, 0.2))
        assert np.all(plant.rotor_speeds <= w_hi + 1e-12)
    assert_allclose(plant.rotor_speeds, w_hi, atol=1e-9)
    for _ in range(400):  # zero torque: the drag brakes the rotors down to w_min, not below
        plant.step(np.zeros(4))
        assert np.all(plant.rotor_speeds >= w_lo - 1e-12)
    assert_allclose(plant.rotor_speeds, w_lo, atol=1e-9)


def test_free_fall_with_minimum_thrust(quad):
    # At w_min with zero torque the rotors stay at w_min (the drag cannot pull
    # them below), so the vehicle falls with the constant minimum thrust:
    # z = z0 + (n c_f w_min^2 / m - g) t^2 / 2, which RK4 integrates exactly.
    plant = Plant(quad, PERIOD)
    w_lo, _ = quad.speed_bounds
    plant.reset([0.1, 0.2, 10.0], rotor_speeds=w_lo)
    for _ in range(200):
        plant.step(np.zeros(4))
    t = plant.t
    f_min = float(np.sum(quad.thrust_coefficients * w_lo**2))
    acc = f_min / quad.mass - quad.gravity
    assert acc < -9.5  # the minimum thrust is small (0.26 N)
    assert plant.body[2] == pytest.approx(10.0 + 0.5 * acc * t**2, abs=1e-9)
    assert plant.body[5] == pytest.approx(acc * t, abs=1e-9)
    assert_allclose(plant.body[[0, 1, 3, 4, 6, 7, 8, 9, 10, 11]], [0.1, 0.2, 0, 0, 0, 0, 0, 0, 0, 0], atol=1e-9)


# --------------------------------------------------------------------- one model
@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_plant_rigid_body_is_the_symbolic_model(name):
    platform = Platform.preset(name)
    plant = Plant(platform, PERIOD)
    rng = np.random.default_rng(3)
    n = platform.n_rotors
    w_lo, w_hi = platform.speed_bounds
    for _ in range(5):
        body = np.concatenate([rng.normal(size=3), rng.normal(size=3), 0.4 * rng.uniform(-1, 1, 3), rng.normal(size=3)])
        w = rng.uniform(w_lo + 50, w_hi - 50)
        tau = rng.uniform(0.0, 0.2, n)
        body_dot, w_dot = plant.derivative(body, w, tau)
        x = np.concatenate([body, platform.thrust_coefficients * w**2])
        expected = state_derivative(platform, x, np.zeros(n), np.zeros((0, 6)))
        assert_allclose(body_dot, expected[:12], rtol=1e-12, atol=1e-10)
        assert_allclose(w_dot, (tau - platform.drag_coefficients * w**2) / platform.rotor_inertias, rtol=1e-12)


def test_one_control_period_is_rk4_of_the_model(quad):
    # A numpy RK4 over state_derivative (the public model) with the same
    # sub-steps gives the same state as the plant's compiled period.
    plant = Plant(quad, PERIOD)
    body0 = np.array([0, 0, 1, 0.5, -0.2, 0.1, 0.1, -0.05, 0.3, 0.4, -0.3, 0.2])
    w0 = np.array([600.0, 650.0, 620.0, 580.0])
    tau = np.array([0.06, 0.03, 0.05, 0.04])
    plant.reset(body0[0:3], velocity=body0[3:6], attitude=body0[6:9], angular_rate=body0[9:12], rotor_speeds=w0)
    plant.step(tau)
    c_f, c_tau, J_r = quad.thrust_coefficients, quad.drag_coefficients, quad.rotor_inertias

    def f(s):
        x = np.concatenate([s[:12], c_f * s[12:] ** 2])
        return np.concatenate(
            [state_derivative(quad, x, np.zeros(4), np.zeros((0, 6)))[:12], (tau - c_tau * s[12:] ** 2) / J_r]
        )

    s, h = np.concatenate([body0, w0]), plant.substep_s
    for _ in range(plant.n_substeps):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert_allclose(plant.body, s[:12], rtol=1e-12, atol=1e-12)
    assert_allclose(plant.rotor_speeds, s[12:], rtol=1e-12)


# --------------------------------------------------------------------- disturbances
def test_disturbances_are_off_by_default(quad):
    assert PlantDisturbances().nominal
    assert Plant(quad, PERIOD).true_platform is quad


def test_gust_adds_its_impulse_only_inside_its_window(quad):
    gust = Gust(start_s=0.1, duration_s=0.2, force_n=(2.0, -1.0, 0.5))
    plant = Plant(quad, PERIOD, disturbances=PlantDisturbances(gust=gust))
    plant.reset([0, 0, 1.5])
    tau = hover_torque(quad, plant)
    for _ in range(100):  # 0.5 s: the window [0.1, 0.3) is a whole number of sub-steps
        plant.step(tau)
    assert_allclose(plant.body[3:6], np.asarray(gust.force_n) * 0.2 / quad.mass, atol=1e-9)
    assert_allclose(plant.body[6:12], 0.0, atol=1e-9)


def test_mass_error_makes_the_nominal_hover_sink(quad):
    plant = Plant(quad, PERIOD, disturbances=PlantDisturbances(mass_scale=1.25))
    plant.reset([0, 0, 1.5])
    tau = hover_torque(quad, plant)
    for _ in range(100):
        plant.step(tau)
    acc = quad.weight / (1.25 * quad.mass) - quad.gravity
    assert plant.body[5] == pytest.approx(acc * 0.5, abs=1e-9)


def test_linear_drag_decays_the_velocity(quad):
    drag = 0.3  # N s/m
    plant = Plant(quad, PERIOD, disturbances=PlantDisturbances(linear_drag=(drag, drag, drag)))
    plant.reset([0, 0, 1.5], velocity=[1.0, -0.5, 0.0])
    tau = hover_torque(quad, plant)
    for _ in range(100):
        plant.step(tau)
    decay = math.exp(-drag * 0.5 / quad.mass)
    assert_allclose(plant.body[3:6], [decay, -0.5 * decay, 0.0], atol=1e-6)


def test_rotor_inertia_effects_add_the_reaction_torque(quad):
    n = quad.n_rotors
    nominal = Plant(quad, PERIOD)
    inertial = Plant(quad, PERIOD, disturbances=PlantDisturbances(rotor_inertia_effects=True))
    body = np.zeros(12)
    body[9:12] = [0.5, -0.3, 0.8]  # rad/s
    w = np.array([500.0, 600.0, 700.0, 650.0])
    tau = np.array([0.08, 0.02, 0.07, 0.05])
    d0, w_dot = nominal.derivative(body, w, tau)
    d1, _ = inertial.derivative(body, w, tau)
    axes = np.array([r.axis for r in quad.rotors]).T * quad.spins
    h = axes @ (quad.rotor_inertias * w)
    moment = -np.cross(body[9:12], h) - axes @ (quad.rotor_inertias * w_dot)
    assert_allclose(d1[9:12] - d0[9:12], np.linalg.solve(quad.inertia, moment), rtol=1e-10, atol=1e-12)
    assert_allclose(d1[:9], d0[:9], atol=1e-12)
    assert n == 4


# --------------------------------------------------------------------- estimate noise and seeds
def test_estimate_noise_is_seeded_and_deterministic(quad):
    noise = EstimateNoise(
        position=(0.01, 0.01, 0.02),
        velocity=(0.05, 0.05, 0.05),
        attitude=(0.01, 0.01, 0.01),
        angular_rate=(0.02, 0.02, 0.02),
        thrust=0.05,
    )
    dist = PlantDisturbances(estimate_noise=noise)

    def draws(seed):
        plant = Plant(quad, PERIOD, disturbances=dist, rng=seed)
        plant.reset([0, 0, 1.5])
        return np.array([plant.measured_state() for _ in range(500)]), plant

    a, plant = draws(7)
    b, _ = draws(7)
    c, _ = draws(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    err = a - plant.true_state()
    assert_allclose(err[:, :12].std(axis=0), noise.body_std, rtol=0.15)
    assert_allclose(err[:, 12:].std(axis=0), 0.05, rtol=0.15)
    # noise never reaches the plant itself
    assert_allclose(plant.body, [0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0])


def test_nominal_plant_hands_over_the_true_state(quad):
    plant = Plant(quad, PERIOD, rng=1)
    plant.reset([0.1, 0.2, 1.5])
    feats = np.array([[0.1, 0.2, 0.0, 0, 0, 0]])
    x = plant.measured_state(feats)
    assert x.shape == (12 + 4 + 1,)
    assert_allclose(x, plant.true_state(feats))
    assert x[-1] == pytest.approx(1.0, abs=1e-12)  # straight below the down-looking camera


def test_non_finite_torque_is_rejected(quad):
    plant = Plant(quad, PERIOD)
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.array([0.1, np.nan, 0.1, 0.1]))


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(mass_scale=20.0), "mass_scale"),
        (dict(thrust_coefficient_scale=1e-9), "thrust_coefficient_scale"),
        (dict(inertia_scale=(1.0, 0.0, 1.0)), "inertia_scale"),
        (dict(linear_drag=-1.0), "linear_drag"),
    ],
)
def test_disturbances_refuse_through_the_api_what_the_files_refuse(kwargs, key):
    """The records carry the file keys' ranges: the same reason from Python and from a scenario file."""
    from pnmpc.errors import ScenarioError
    from pnmpc.sim import Scenario

    with pytest.raises(ScenarioError) as api:
        PlantDisturbances(**kwargs)
    data = {
        "name": "x",
        "platform": "quad_x",
        "duration_s": 1.0,
        "control_rate_hz": 200,
        "features": [{"motion": "static", "position": [0, 0, 0]}],
        "reference": {"type": "hover", "position": [0, 0, 1.5]},
        "plant": {key: list(v) if isinstance(v, tuple) else v for key, v in kwargs.items()},
    }
    with pytest.raises(ScenarioError) as file:
        Scenario.from_dict(data)
    assert f"plant.{key}" in str(file.value)
    assert api.value.reason.split(", got")[0] in str(file.value)


def test_plant_time_steps_have_the_file_ranges(quad):
    from pnmpc.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"Plant\.substep_s: must be in \[1e-05, 0\.001\] s"):
        Plant(quad, PERIOD, substep_s=0.01)
    with pytest.raises(ScenarioError, match=r"Plant\.control_period_s: must be in \[0\.0005, 0\.1\] s"):
        Plant(quad, 10.0)
