"""Closed-loop tests (pnmpc.sim.simulate): short versions of the built-in scenarios.

The short increasing-speed run compresses the speed ramp into 4 s (1.5 to
2.5 m/s, peak accelerations ~6 m/s^2) so that it is demanding from the start;
it uses the built-in scenario's controller, camera and predictor settings.
Each distinct controller configuration costs one solver build (cached).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from pnmpc import Platform, c_beta_from_pose, state_derivative
from pnmpc.controller import SolverStatus
from pnmpc.model import thrust_rate_values
from pnmpc.sim import BackAndForthMotion, LogColumns, Scenario, SimulationDivergedError, read_log, simulate

CONVENTION_COLUMNS_QUAD_P1 = (
    ["t", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz"]
    + ["f1", "f2", "f3", "f4", "u1", "u2", "u3", "u4", "tau1", "tau2", "tau3", "tau4", "cb1"]
    + ["ref_px", "ref_py", "ref_pz", "feat1_x", "feat1_y", "feat1_z", "solve_ms", "status"]
)


def short_increasing_speed(**overrides) -> Scenario:
    sc = Scenario.load("increasing-speed")
    motion = BackAndForthMotion((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 1.5, 2.5, 4.0)
    return dataclasses.replace(sc, duration_s=4.0, features=(motion,)).with_overrides(**overrides)


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("increasing-speed")
    return simulate(short_increasing_speed(), out_dir=out, progress=False, plots=True)


@pytest.fixture(scope="module")
def ablation_run():
    return simulate(short_increasing_speed(perception=False), progress=False, plots=False)


@pytest.fixture(scope="module")
def circle_runs():
    sc = Scenario.load("circle-hover").with_overrides(duration=4.0)
    return {p: simulate(sc.with_overrides(platform=p), progress=False, plots=False) for p in ("quad_x", "hex_tilted")}


def logged_state(log, n: int, k: int) -> np.ndarray:
    body = [log[c][k] for c in ("px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz")]
    return np.array(body + [log[f"f{i + 1}"][k] for i in range(n)])


# --------------------------------------------------------------------- increasing-speed
def test_marker_stays_in_view_recomputed_from_pose_and_true_feature(fast_run):
    log, platform = fast_run.log, fast_run.scenario.platform
    cos_alpha = platform.sensor.cos_fov
    K = len(log["t"])
    assert K == 800 and fast_run.summary["status"] == "completed"
    cb = np.empty(K)
    for k in range(K):
        x = np.concatenate([logged_state(log, 4, k), [0.0]])
        feat = np.array([[log["feat1_x"][k], log["feat1_y"][k], log["feat1_z"][k], 0, 0, 0]])
        cb[k] = c_beta_from_pose(platform, x, feat)[0]
    np.testing.assert_allclose(cb, log["cb1"], atol=1e-8)  # the logged cb is the true one
    after = log["t"] >= 0.5
    assert cb[after].min() >= cos_alpha - 0.02
    # the constraint is at work: the marker comes close to the border
    assert cb[after].min() <= cos_alpha + 0.05
    assert fast_run.summary["min_c_beta_after_settle"] == pytest.approx(cb[after].min(), abs=1e-8)


def test_x_is_tracked_and_the_marker_is_fast(fast_run):
    s = fast_run.summary
    assert s["tracking_rms_x_m"] <= 0.35
    assert s["marker_peak_speed_mps"] >= 2.4
    # a QP that stops at its iteration limit falls back (1 of 800 steps here); never a run of them
    assert s["fallback_steps"] <= 0.005 * s["steps"]
    fallback = np.char.startswith(fast_run.log["status"].astype(str), "fallback")
    assert not np.any(fallback[:-1] & fallback[1:])


def test_commanded_torques_and_thrusts_stay_within_the_limits(fast_run):
    """What the controller *commanded* (tau_cmd), not what the plant applied after saturating."""
    log, platform = fast_run.log, fast_run.scenario.platform
    f = np.column_stack([log[f"f{i + 1}"] for i in range(4)])
    cmd = np.column_stack([log[f"tau_cmd{i + 1}"] for i in range(4)])
    applied = np.column_stack([log[f"tau{i + 1}"] for i in range(4)])
    g_lo, g_hi = platform.thrust_bounds
    t_lo, t_hi = platform.torque_bounds
    assert np.all(f >= g_lo - 1e-9) and np.all(f <= g_hi + 1e-9)
    assert np.all(np.isfinite(cmd))
    assert np.all(cmd >= t_lo - 1e-12) and np.all(cmd <= t_hi + 1e-12)
    # the plan itself respected the motor (eq. 9 as a box on the torque): within the QP's tolerance
    assert np.max(log["tau_excess"]) <= 1e-3 * t_hi.max()
    assert fast_run.summary["torque_command_outside_steps"] == 0
    # so the plant never had to saturate, and the run does use the torque range
    np.testing.assert_allclose(applied, cmd, atol=1e-12)
    assert fast_run.summary["torque_saturated_steps"] == 0
    assert fast_run.summary["torque_peak_use"] >= 0.9 or fast_run.summary["torque_low_use"] <= 0.1
    # the logged gamma_dot is what the commanded torque gives at the logged forces (the motor model)
    u = np.column_stack([log[f"u{i + 1}"] for i in range(4)])
    for k in range(0, len(log["t"]), 37):
        np.testing.assert_allclose(u[k], thrust_rate_values(platform, f[k], cmd[k]), rtol=1e-8, atol=1e-6)
    assert 0.0 <= fast_run.summary["thrust_peak_use"] <= 1.0


def test_constant_bounds_plans_leave_the_torque_range_and_the_summary_says_so():
    """The paper's eq. 14f frozen at hover: far from hover its plans ask torques the motor cannot give.

    The guard clamps the command, so the command stays inside the range, and
    the summary counts the steps whose plan left it (a detector that works).
    """
    from pnmpc._cli_text import torque_command_warning
    from pnmpc.options import InputBounds

    base = short_increasing_speed(duration=2.0)
    sc = dataclasses.replace(base, controller=dataclasses.replace(base.controller, input_bounds=InputBounds.CONSTANT))
    run = simulate(sc, progress=False, plots=False)
    log, platform = run.log, sc.platform
    t_lo, t_hi = platform.torque_bounds
    cmd = np.column_stack([log[f"tau_cmd{i + 1}"] for i in range(4)])
    assert np.all(cmd >= t_lo - 1e-12) and np.all(cmd <= t_hi + 1e-12)
    outside = np.asarray(log["tau_excess"]) > 0.01 * t_hi.max()
    assert run.summary["torque_command_outside_steps"] == int(outside.sum()) >= 0.02 * len(log["t"])
    assert run.summary["torque_command_max_excess_Nm"] == pytest.approx(np.max(log["tau_excess"]))
    warning = torque_command_warning(run.summary)
    assert warning is not None and "constant" in warning and "motor_torque" in warning


def test_logged_accelerations_agree_with_the_logged_forces(fast_run):
    log, platform = fast_run.log, fast_run.scenario.platform
    errors = []
    for k in range(0, len(log["t"]), 8):
        x_dot = state_derivative(platform, logged_state(log, 4, k), np.zeros(4), np.zeros((0, 6)))
        a = np.array([log["ax"][k], log["ay"][k], log["az"][k]])
        errors.append(np.linalg.norm(a - x_dot[3:6]))
    assert np.median(errors) <= 0.5
    assert np.max(errors) <= 1e-6  # the nominal plant is the model: equal up to the CSV's 10 digits


def test_log_csv_has_the_conventions_columns_and_is_readable(fast_run):
    path = fast_run.out_dir / "log.csv"
    header = path.read_text().splitlines()[0].split(",")
    assert header[: len(CONVENTION_COLUMNS_QUAD_P1)] == CONVENTION_COLUMNS_QUAD_P1
    assert header == list(LogColumns(4, 1).names)
    assert {"est1_x", "est1_y", "est1_z", "ax", "ay", "az", "step_ms", "feedback_ms"} <= set(header)
    log = read_log(path)
    assert len(log["t"]) == 800
    np.testing.assert_allclose(log["t"], np.arange(800) * 0.005, atol=1e-9)
    np.testing.assert_allclose(log["px"], fast_run.log["px"], rtol=1e-9, atol=1e-12)
    assert set(log["status"]) <= {s.value for s in SolverStatus}
    summary = json.loads((fast_run.out_dir / "summary.json").read_text())
    assert summary["scenario"] == "increasing-speed" and summary["platform"] == "quad_x"
    assert summary["perception"] is True and summary["seed"] == 0
    for key in ("median", "p99", "max"):
        assert summary["solve_ms"][key] > 0 and summary["feedback_ms"][key] >= 0
    assert summary["real_time_factor"] > 0


def test_pages_are_written(fast_run):
    names = sorted(p.name for p in fast_run.plots)
    assert names == ["timing.png", "tracking.png"]
    for p in fast_run.plots:
        assert p.stat().st_size > 20_000  # a full page, not an empty canvas


def test_without_perception_the_marker_is_lost(ablation_run, fast_run):
    cos_alpha = ablation_run.scenario.platform.sensor.cos_fov
    assert ablation_run.summary["perception"] is False
    assert ablation_run.summary["min_c_beta_after_settle"] < cos_alpha - 0.05
    assert fast_run.summary["min_c_beta_after_settle"] >= cos_alpha - 0.02


# --------------------------------------------------------------------- circle-hover
def test_circle_hover_hexarotor_holds_position_the_quadrotor_moves(circle_runs):
    quad, hexa = circle_runs["quad_x"].summary, circle_runs["hex_tilted"].summary
    for s in (quad, hexa):
        assert s["status"] == "completed"
        assert s["min_c_beta"] >= s["cos_alpha"] - 0.02  # both keep the marker in view
    assert hexa["tracking_rms_3d_m"] <= 0.5 * quad["tracking_rms_3d_m"]
    assert hexa["tilt_rms_deg"] < quad["tilt_rms_deg"]
    assert quad["tracking_rms_3d_m"] >= 0.1  # the quadrotor has to move


# --------------------------------------------------------------------- failures and determinism
def test_a_failing_run_leaves_a_readable_log_and_a_failed_summary(tmp_path):
    sc = short_increasing_speed(duration=1.0)

    def explode(k, t, result):
        if k == 50:
            raise RuntimeError("injected at step 50")

    with pytest.raises(RuntimeError, match="injected"):
        simulate(sc, out_dir=tmp_path, progress=False, callback=explode)
    log = read_log(tmp_path / "log.csv")
    assert len(log["t"]) == 51  # steps 0..50 were written before the callback raised
    assert log["t"][-1] == pytest.approx(0.25)
    assert np.all(np.isfinite(log["px"]))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"].startswith("failed: RuntimeError: injected at step 50")
    assert summary["steps"] == 51
    assert not (tmp_path / "tracking.png").exists()


def test_a_vehicle_too_heavy_to_hover_is_flagged_when_it_goes_through_the_ground(tmp_path):
    """The built-in plant has no floor: a fall is a divergence once B is 0.1 m below z = 0.

    Four times the mass (quad_x cannot lift it): it falls without flipping, so the tilt
    check alone would let the run "complete" far underground.  The fall from
    z0 = 1.5 m to -0.1 m takes at least the free fall's time and at most that of the
    net acceleration g - T_max / m_true with every motor at full thrust from t = 0.
    """
    from pnmpc.sim.plant import PlantDisturbances

    sc = short_increasing_speed(duration=3.0)
    sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, disturbances=PlantDisturbances(mass_scale=4.0)))
    p = sc.platform
    m_true, g, drop = 4.0 * p.mass, 9.81, sc.initial_body_state()[2] + 0.1
    t_max = float(np.sum(p.thrust_bounds[1]))
    assert t_max < m_true * g  # it cannot hover
    earliest, latest = math.sqrt(2 * drop / g), math.sqrt(2 * drop / (g - t_max / m_true))
    with pytest.raises(SimulationDivergedError, match="through the ground") as err:
        simulate(sc, out_dir=tmp_path, progress=False, plots=False)
    t_crash = float(str(err.value).split("t = ")[1].split(" s")[0])
    assert earliest <= t_crash <= latest + 0.05  # + the motors' lag is inside `latest`'s slack
    log = read_log(tmp_path / "log.csv")
    # Flagged at the first step that ends below: the last row (the state at its start) is still above.
    assert t_crash == pytest.approx(log["t"][-1] + sc.control_period_s)
    assert log["pz"][-1] >= -0.1 > log["pz"][-1] + log["vz"][-1] * sc.control_period_s - 0.01
    assert np.degrees(np.max(np.abs(np.column_stack([log["roll"], log["pitch"]])))) < 60  # far from flipping
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"].startswith("failed: SimulationDivergedError")


def test_a_scenario_below_z_0_puts_its_ground_there():
    """Markers 2 m below the origin, the vehicle 1.5 m above them: not "through the ground", and the
    run is the one at z = 0 moved down by 2 m (nothing in the loop depends on the height itself)."""
    from pnmpc.sim.divergence import ground_height

    level = short_increasing_speed(duration=1.0)
    motion = BackAndForthMotion((0.0, 0.0, -2.0), (2.0, 0.0, -2.0), 1.5, 2.5, 4.0)
    low = dataclasses.replace(level, features=(motion,))
    assert low.initial_body_state()[2] == pytest.approx(-0.5)
    assert ground_height(-0.5, np.array([-2.0])) == -2.0 and ground_height(1.5, np.array([0.0])) == 0.0
    a, b = simulate(level, progress=False, plots=False), simulate(low, progress=False, plots=False)
    assert b.summary["status"] == "completed"
    assert b.summary["min_c_beta"] == pytest.approx(a.summary["min_c_beta"], abs=1e-6)
    np.testing.assert_allclose(b.log["pz"], a.log["pz"] - 2.0, atol=1e-6)
    np.testing.assert_allclose(b.log["px"], a.log["px"], atol=1e-6)


def test_an_interrupted_run_says_so(tmp_path):
    sc = short_increasing_speed(duration=1.0)

    def ctrl_c(k, t, result):
        if k == 20:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(sc, out_dir=tmp_path, progress=False, callback=ctrl_c)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps"] == 21
    assert len(read_log(tmp_path / "log.csv")["t"]) == 21


def test_runs_are_deterministic_for_a_seed():
    sc = short_increasing_speed(duration=0.5)
    a = simulate(sc, progress=False).log
    b = simulate(sc, progress=False).log
    c = simulate(sc.with_overrides(seed=1), progress=False).log
    timing = {"solve_ms", "feedback_ms", "step_ms"}
    for name in a:
        if name not in timing:
            assert np.array_equal(a[name], b[name]), name
    assert not np.array_equal(a["est1_z"], c["est1_z"])  # the camera noise follows the seed
    assert math.isclose(a["t"][-1], 0.495)
    assert Platform.preset("quad_x") == sc.platform


CONVENTIONS_STYLE_SCENARIO = """\
name: my_run
platform: quad_x
duration_s: 8.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5}
features:
  - {motion: back_and_forth, start: [0, 0, 0], end: [2, 0, 0], speed_start_mps: 0.3, speed_end_mps: 3.0,
     ramp_time_s: 8.0}
reference: {type: follow_feature, offset: [0, 0, 1.5]}
controller: {horizon_steps: 20, horizon_s: 1.0}
"""


def test_a_user_file_with_only_the_conventions_keys_keeps_the_marker_in_view(tmp_path):
    """The scenario defaults (not a built-in's pinned values) hold the FoV at 1 s horizon."""
    path = tmp_path / "my_run.yaml"
    path.write_text(CONVENTIONS_STYLE_SCENARIO)
    scenario = Scenario.load(path)
    result = simulate(scenario, out_dir=tmp_path / "out", progress=False, plots=False)
    log = result.log
    platform = scenario.platform
    t = log["t"]
    cb = np.array(
        [
            c_beta_from_pose(
                platform,
                np.concatenate([logged_state(log, platform.n_rotors, k), [0.0]]),
                np.array([[log["feat1_x"][k], log["feat1_y"][k], log["feat1_z"][k], 0, 0, 0]]),
            )[0]
            for k in range(len(t))
        ]
    )
    cos_alpha = platform.sensor.cos_fov
    settled = t >= 0.5
    assert cb[settled].min() >= cos_alpha - 0.02  # the tolerance
    assert result.summary["marker_peak_speed_mps"] >= 2.5
    x_rms = math.sqrt(np.mean((log["px"][settled] - log["ref_px"][settled]) ** 2))
    assert x_rms <= 0.35


def test_the_scenarios_loose_qp_tolerance_stays_near_a_tight_solve(monkeypatch):
    """increasing-speed solves its QPs to qp_tol 1e-2 (fewer IPM iterations): the commands it sends
    must stay near those of a tightly solved QP (1e-6) given the same inputs, step after step.
    Measured on the first 4 s: 3.1 N/s apart at the median, 14 N/s at the 99th percentile (20 s:
    4.0 and 26.5 N/s; docs/design.md), where the commands span about -35 to 48 N/s."""
    from pnmpc.controller import NMPC

    sc = Scenario.load("increasing-speed").with_overrides(duration=4.0)
    assert sc.controller.qp_tol == 1e-2
    seen = []
    step = NMPC.step

    def recording(self, x, reference, features):
        seen.append((x.copy(), reference.copy(), features.copy()))
        return step(self, x, reference, features)

    monkeypatch.setattr(NMPC, "step", recording)
    loose = simulate(sc, progress=False, plots=False)
    monkeypatch.setattr(NMPC, "step", step)
    kwargs = sc.controller.nmpc_kwargs(sc.control_period_s, sc.platform)
    tight = NMPC(sc.controller.controller_platform(sc.platform), n_features=1, **{**kwargs, "qp_tol": 1e-6})
    u_tight = np.array([tight.step(x, r, f).u for x, r, f in seen])
    u_loose = np.column_stack([loose.log[f"u{i + 1}"] for i in range(4)])
    gap = np.abs(u_loose - u_tight).max(axis=1)  # N/s, the worst rotor of each step
    assert np.median(gap) <= 6.0 and np.percentile(gap, 99) <= 30.0
    assert loose.summary["torque_command_outside_steps"] == 0


def test_motor_torque_and_thrust_rate_formulations_give_the_same_closed_loop():
    """Eq. 9 two ways: the torque as the decision variable with a box, and the paper's
    u = gamma_dot with the nonlinear torque constraint.  Same optimal control problem up to
    the discretisation (one holds the torque over a shooting interval, the other gamma_dot),
    so the same flight: measured 8 mm apart at most, c_beta 0.0025, torques 1.4e-3 N m (median).

    At the NMPC's QP tolerance (1e-4), not the scenario's 1e-2: a QP solved that loosely gives each
    formulation its own inexact step, and the two flights part by up to 10 cm on one axis in 4 s (3.4 cm
    at 3e-3, 1.6 cm at 1e-3, 0.7 cm at 1e-4; docs/design.md), which would hide a real difference."""
    from pnmpc.options import InputVariable

    base = short_increasing_speed()
    base = dataclasses.replace(base, controller=dataclasses.replace(base.controller, qp_tol=None))
    runs = {
        variable: simulate(
            dataclasses.replace(base, controller=dataclasses.replace(base.controller, input_variable=variable)),
            progress=False,
            plots=False,
        )
        for variable in (InputVariable.MOTOR_TORQUE, InputVariable.THRUST_RATE)
    }
    torque, rate = runs[InputVariable.MOTOR_TORQUE], runs[InputVariable.THRUST_RATE]
    assert torque.summary["input_variable"] == "motor_torque" and rate.summary["input_variable"] == "thrust_rate"
    gap = np.linalg.norm(rate.position - torque.position, axis=1)
    assert gap.max() <= 0.02  # m
    assert np.abs(rate.log["cb1"] - torque.log["cb1"]).max() <= 0.01
    cmd = lambda r: np.column_stack([r.log[f"tau_cmd{i + 1}"] for i in range(4)])  # noqa: E731
    t_hi = base.platform.torque_bounds[1].max()
    assert np.median(np.abs(cmd(rate) - cmd(torque))) <= 0.025 * t_hi
    # both respect the motor
    assert rate.summary["torque_command_outside_steps"] == 0 == torque.summary["torque_command_outside_steps"]
