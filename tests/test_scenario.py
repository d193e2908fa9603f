"""Tests of scenario files (pnmpc.sim.scenario) and the reference generators."""

from __future__ import annotations

import dataclasses
import math
import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from input_cases import SCENARIO_BASE as BASE
from pnmpc import Platform, PlatformError, ScenarioError
from pnmpc.options import CBetaWeightLaw, CostWeights, InputBounds, QPSolver
from pnmpc.perception import MotionModel
from pnmpc.sim import (
    BackAndForthMotion,
    FollowFeatureReference,
    HoverReference,
    ReferenceType,
    Scenario,
    builtin_scenarios,
)
from pnmpc.sim.scenario import SCENARIO_SLACK_L2


def write(tmp_path: Path, data, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def variant(**changes):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = data
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return data


def load_error(tmp_path, data) -> str:
    path = write(tmp_path, data)
    with pytest.raises(ScenarioError) as info:
        Scenario.load(path)
    message = str(info.value)
    assert str(path) in message  # every message names the file
    return message


# --------------------------------------------------------------------- built-ins
def test_the_three_builtins_are_listed_with_a_description():
    items = builtin_scenarios()
    assert set(items) >= {"increasing-speed", "circle-hover", "flight"}
    assert all(desc and "\n" not in desc for desc in items.values())


@pytest.mark.parametrize("name", ["increasing-speed", "circle-hover", "flight"])
def test_builtins_load_and_start_with_the_marker_in_view(name):
    sc = Scenario.load(name)
    assert sc.name == name
    assert sc.source == f"builtin:{name}"
    assert sc.n_features == 1
    assert (sc.initial_c_beta() >= sc.platform.sensor.cos_fov).all()


def test_increasing_speed_geometry_matches_the_paper():
    sc = Scenario.load("increasing-speed")
    motion = sc.features[0]
    assert isinstance(motion, BackAndForthMotion)
    assert motion.length_m == pytest.approx(2.0)
    assert motion.speed_end_mps >= 3.0
    offset = np.asarray(sc.reference.generator.offset)
    assert offset[2] == pytest.approx(1.5)
    # hovering above the near end, the far end is outside the view
    platform = sc.platform
    x = np.concatenate([[0, 0, 1.5], np.zeros(9), platform.hover_thrusts(), [0.0]])
    from pnmpc import c_beta_from_pose

    far = c_beta_from_pose(platform, x, np.array([[2.0, 0, 0, 0, 0, 0]]))[0]
    assert far < platform.sensor.cos_fov


def test_circle_hover_radius_is_just_outside_the_view_at_hover():
    from pnmpc import c_beta_from_pose

    sc = Scenario.load("circle-hover")
    assert sc.reference.type is ReferenceType.HOVER
    for preset in ("quad_x", "hex_tilted"):
        platform = Platform.preset(preset)
        x = np.concatenate([sc.reference.generator.position, np.zeros(9), platform.hover_thrusts(), [0.0]])
        marker = sc.feature_states(0.0)
        cb = c_beta_from_pose(platform, x, marker)[0]
        alpha = math.degrees(math.acos(cb)) - math.degrees(platform.sensor.fov_half_angle)
        assert 0.5 < alpha < 8.0  # just outside: a few degrees beyond the half-angle


# --------------------------------------------------------------------- bad input
def test_unknown_motion_type_names_file_feature_and_allowed_types(tmp_path):
    data = variant()
    data["features"][0] = {"motion": "spiral", "center": [0, 0, 0]}
    msg = load_error(tmp_path, data)
    assert "features[0]" in msg and "motion" in msg and "spiral" in msg
    assert "back_and_forth" in msg and "circle" in msg  # the allowed values


@pytest.mark.parametrize(
    "key, value, named",
    [
        ("control_rate_hz", -200, "control_rate_hz"),
        ("control_rate_hz", 0, "control_rate_hz"),
        ("camera__rate_hz", -60, "camera.rate_hz"),
        ("camera__latency_s", -0.1, "camera.latency_s"),
        ("camera__dropout", 1.0, "camera.dropout"),
        ("duration_s", 0, "duration_s"),
        ("controller__horizon_s", -1.0, "controller.horizon_s"),
        ("controller__horizon_steps", 1, "controller.horizon_steps"),
    ],
)
def test_negative_or_zero_rates_and_times_are_rejected(tmp_path, key, value, named):
    msg = load_error(tmp_path, variant(**{key: value}))
    assert f"'{named}'" in msg
    assert "must be" in msg  # states the allowed range


def test_missing_platform_key(tmp_path):
    msg = load_error(tmp_path, variant(platform=None))
    assert "'platform'" in msg and "missing" in msg


def test_missing_platform_file_names_the_file_and_the_presets(tmp_path):
    msg = load_error(tmp_path, variant(platform="no_such_platform.yaml"))
    assert "'platform'" in msg and "no_such_platform.yaml" in msg and "quad_x" in msg


def test_feature_behind_the_camera(tmp_path):
    data = variant()
    data["features"] = [{"motion": "static", "position": [0, 0, 3.0]}]  # above the down-looking camera
    data["reference"] = {"type": "hover", "position": [0, 0, 1.5]}
    msg = load_error(tmp_path, data)
    assert "'features[0]'" in msg and "behind the camera" in msg


def test_feature_outside_the_view_but_in_front_is_allowed(tmp_path):
    data = variant()
    data["features"] = [{"motion": "static", "position": [1.4, 0, 0]}]
    data["reference"] = {"type": "hover", "position": [0, 0, 1.5]}
    sc = Scenario.load(write(tmp_path, data))
    assert 0 < sc.initial_c_beta()[0] < sc.platform.sensor.cos_fov


@pytest.mark.parametrize(
    "dotted, named",
    [
        ("bogus", "bogus"),
        ("camera__iso", "camera.iso"),
        ("controller__gain", "controller.gain"),
        ("controller__weights__jerk", "controller.weights.jerk"),
        ("plant__wind", "plant.wind"),
        ("predictor__order", "predictor.order"),
    ],
)
def test_unknown_keys_are_rejected(tmp_path, dotted, named):
    msg = load_error(tmp_path, variant(**{dotted: 1}))
    assert f"'{named}'" in msg and "unknown key" in msg and "allowed keys" in msg


def test_malformed_yaml_names_the_line(tmp_path):
    msg = load_error(tmp_path, "name: x\nplatform: [quad_x\nduration_s: 1\n")
    assert "malformed YAML" in msg and "line" in msg


def test_duplicate_keys_are_rejected(tmp_path):
    text = yaml.safe_dump(BASE) + "duration_s: 5.0\n"
    msg = load_error(tmp_path, text)
    assert "duplicate key" in msg and "duration_s" in msg


def test_bad_enum_values_list_the_choices(tmp_path):
    msg = load_error(tmp_path, variant(controller__input_bounds="sometimes"))
    assert "'controller.input_bounds'" in msg and "constant" in msg and "motor_torque" in msg
    msg = load_error(tmp_path, variant(predictor__model="kalman"))
    assert "'predictor.model'" in msg and "constant_velocity" in msg


def test_bad_platform_file_raises_platform_error_naming_it(tmp_path):
    (tmp_path / "bad.yaml").write_text("name: bad\nmass: -1\n")
    with pytest.raises(PlatformError, match=r"bad.yaml"):
        Scenario.load(write(tmp_path, variant(platform="bad.yaml")))


def test_unknown_scenario_name_lists_the_builtins():
    with pytest.raises(ScenarioError, match="increasing-speed"):
        Scenario.load("no-such-scenario")


# --------------------------------------------------------------------- paths, options, defaults
def test_relative_platform_path_resolves_against_the_scenario_folder(tmp_path, monkeypatch):
    folder = tmp_path / "cfg"
    folder.mkdir()
    shutil.copy(resources.files("pnmpc") / "presets" / "hex_tilted.yaml", folder / "my_hex.yaml")
    path = write(folder, variant(platform="my_hex.yaml"))
    monkeypatch.chdir(tmp_path)  # not the scenario's folder
    sc = Scenario.load(path)
    assert sc.platform.n_rotors == 6
    assert sc.platform == Platform.preset("hex_tilted")


def test_controller_options_map_to_nmpc_arguments(tmp_path):
    data = variant()
    data["controller"].update(
        {
            "input_bounds": "motor_torque",
            "qp_solver": "FULL_CONDENSING_QPOASES",
            "slack_l1": 1000.0,
            "qp_mu0": 300.0,
            "qp_tol": 1e-2,
            "weights": {"position": [10, 20, 30], "terminal_scale": 0.5},
            "c_beta_weight": {"high": 100, "low": 1},
            "perception": False,
        }
    )
    sc = Scenario.load(write(tmp_path, data))
    kw = sc.controller.nmpc_kwargs(0.005)
    assert kw["horizon_steps"] == 20 and kw["horizon_s"] == 1.0 and kw["control_period_s"] == 0.005
    assert kw["input_bounds"] is InputBounds.MOTOR_TORQUE
    assert kw["qp_solver"] is QPSolver.FULL_CONDENSING_QPOASES
    # an unset slack_l2 takes the scenario default, not the NMPC one
    assert kw["slack_l1"] == 1000.0 and kw["slack_l2"] == SCENARIO_SLACK_L2
    assert kw["qp_mu0"] == 300.0
    assert kw["qp_tol"] == 1e-2
    default_kw = Scenario.load(write(tmp_path, variant())).controller.nmpc_kwargs(0.005)
    assert "qp_mu0" not in default_kw and "qp_tol" not in default_kw  # the NMPC's
    assert kw["weights"] == CostWeights(position=(10.0, 20.0, 30.0), terminal_scale=0.5)
    assert kw["c_beta_weight"] == CBetaWeightLaw(high=100.0, low=1.0)
    assert kw["perception"] is False


def test_defaults_initial_state_and_predictor(tmp_path):
    sc = Scenario.load(write(tmp_path, variant(camera=None)))
    assert sc.camera.rate_hz == 60.0 and sc.seed == 0
    assert sc.predictor.model is MotionModel.CONSTANT_ACCELERATION
    assert sc.predictor.preview_s == 0.4
    body = sc.initial_body_state()
    assert_allclose(body[0:3], [0, 0, 1.5])  # hover at the reference's first point
    assert_allclose(body[3:], 0.0)
    assert sc.plant.disturbances.nominal
    assert sc.n_steps == 400 and sc.control_period_s == pytest.approx(0.005)


def test_plant_block_builds_disturbances(tmp_path):
    data = variant(
        plant={
            "mass_scale": 1.1,
            "inertia_scale": 1.2,
            "linear_drag": [0.1, 0.1, 0.2],
            "rotor_inertia_effects": True,
            "gust": {"start_s": 1.0, "duration_s": 0.5, "force": [2, 0, 0]},
            "estimate_noise": {"position": 0.01, "attitude": [0.01, 0.01, 0.02]},
        }
    )
    d = Scenario.load(write(tmp_path, data)).plant.disturbances
    assert d.mass_scale == 1.1 and d.inertia_scale == (1.2, 1.2, 1.2) and d.linear_drag == (0.1, 0.1, 0.2)
    assert d.rotor_inertia_effects and d.gust.force_n == (2.0, 0.0, 0.0)
    assert d.estimate_noise.position == (0.01, 0.01, 0.01) and d.estimate_noise.attitude == (0.01, 0.01, 0.02)
    assert not d.nominal


def test_overrides_return_a_new_validated_scenario():
    sc = Scenario.load("circle-hover")
    hexa = sc.with_overrides(platform="hex_tilted", duration=3.5, seed=4, perception=False)
    assert hexa.platform.name == "hex_tilted" and hexa.duration_s == 3.5 and hexa.seed == 4
    assert hexa.controller.perception is False and hexa.n_steps == 700
    assert sc.platform.name == "quad_x" and sc.duration_s == 20.0 and sc.controller.perception  # unchanged
    with pytest.raises(ScenarioError, match="duration"):
        sc.with_overrides(duration=-1.0)
    with pytest.raises(ScenarioError, match="seed"):
        sc.with_overrides(seed=-3)
    with pytest.raises(PlatformError, match=r"nope.yaml"):
        sc.with_overrides(platform="nope.yaml")


# --------------------------------------------------------------------- reference generators
def test_follow_feature_reference_is_prediction_plus_offset():
    gen = FollowFeatureReference(offset=(0.0, 0.5, 1.5), yaw=0.2)
    feats = np.zeros((21, 2, 6))
    feats[:, 0, 0] = np.linspace(0, 1, 21)
    feats[:, 0, 3] = 1.0
    feats[:, 1, 0:3] = 9.0  # another feature, ignored
    ref = gen(np.linspace(0, 1, 21), feats)
    assert ref.shape == (21, 18)
    assert_allclose(ref[:, 0], np.linspace(0, 1, 21))
    assert_allclose(ref[:, 1:3], [[0.5, 1.5]] * 21)
    assert_allclose(ref[:, 3:6], [[1.0, 0.0, 0.0]] * 21)
    assert_allclose(ref[:, 8], 0.2)
    assert_allclose(np.delete(ref, [0, 1, 2, 3, 4, 5, 8], axis=1), 0.0)


def test_hover_reference_holds_the_point():
    gen = HoverReference(position=(1.0, 2.0, 3.0))
    ref = gen(np.linspace(0, 1, 11), np.zeros((11, 1, 6)))
    assert ref.shape == (11, 18)
    assert_allclose(ref[:, 0:3], [[1.0, 2.0, 3.0]] * 11)
    assert_allclose(ref[:, 3:], 0.0)
    assert gen.reference_type is ReferenceType.HOVER


# --------------------------------------------------------------------- one declaration per range (#12)

from dataclasses import fields as _fields  # noqa: E402

from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig  # noqa: E402


@pytest.mark.parametrize(
    ("record", "section", "key", "value", "expected"),
    [
        (CameraConfig, "camera", "rate_hz", 0, "must be in [0.1, 1000] Hz, got 0"),
        (CameraConfig, "camera", "dropout", 1.0, "must be in [0, 1), got 1.0"),
        (PredictorConfig, "predictor", "preview_s", -1, "must be in (0, 60] s, got -1"),
        (PredictorConfig, "predictor", "model", "kalman", "must be one of constant_velocity, constant_acceleration"),
        (InitialState, "initial", "velocity", [0, 0, 1e9], "must be in [-50, 50] m/s, got 1000000000.0"),
        (PlantConfig, "plant", "substep_s", 0.01, "must be in [1e-05, 0.001] s, got 0.01"),
        # RuntimeOptions's own range (options.slack_l1), reported at the file's key
        (ControllerConfig, "controller", "slack_l1", 0, "must be in (0, 1e+09] (weight), got 0"),
        (ControllerConfig, "controller", "qp_mu0", 0, "must be in (0, 1000000], got 0"),
        (ControllerConfig, "controller", "qp_tol", 2, "must be in (0, 1], got 2"),
        (ControllerConfig, "controller", "horizon_steps", 1, "must be an integer in [2, 500] steps, got 1"),
        (
            ControllerConfig,
            "controller",
            "qp_solver",
            "hpipm",
            "must be one of partial_condensing_hpipm, full_condensing_hpipm, full_condensing_qpoases, got 'hpipm'",
        ),
        (ControllerConfig, "controller", "perception", "yes", "must be true or false, got 'yes'"),
    ],
)
def test_api_and_file_refuse_a_value_with_the_same_reason(tmp_path, record, section, key, value, expected):
    with pytest.raises(ScenarioError) as api:
        record(**{key: value})
    field = api.value.field  # the key, or one entry of it (velocity[2])
    assert field.startswith(key), field
    prefix = f"{record.__name__}.{field}"
    assert str(api.value).startswith(prefix + ": ") and expected in str(api.value), str(api.value)
    reason = str(api.value)[len(prefix) + 2 :]
    data = variant(**{f"{section}__{key}": value})
    message = load_error(tmp_path, data)
    assert message.endswith(f": key '{section}.{field}': {reason}"), (message, reason)


@pytest.mark.parametrize("record, section", [(CameraConfig, "camera"), (PredictorConfig, "predictor")])
def test_the_keys_of_a_section_are_the_fields_of_its_record(tmp_path, record, section):
    """A key is declared once, as a field of the record: the unknown-key message lists exactly the fields."""
    message = load_error(tmp_path, variant(**{f"{section}__no_such_key": 1}))
    assert message.endswith(f"allowed keys: {', '.join(sorted(f.name for f in _fields(record)))}"), message


def test_a_rendered_camera_refuses_simulated_dropouts():
    """camera.dropout would be silently ignored by the rendered camera: the file is refused instead."""
    from pnmpc.errors import ScenarioError
    from pnmpc.sim import Scenario

    data = {
        "name": "x",
        "platform": "quad_x",
        "duration_s": 1.0,
        "control_rate_hz": 200,
        "camera": {"model": "rendered", "dropout": 0.1},
        "plant": {"engine": "mujoco"},
        "features": [{"motion": "static", "position": [0, 0, 0]}],
        "reference": {"type": "hover", "position": [0, 0, 1.5]},
    }
    with pytest.raises(ScenarioError, match=r"camera\.dropout.*must be 0 with camera\.model: rendered"):
        Scenario.from_dict(data)
    data["camera"]["dropout"] = 0.0
    assert Scenario.from_dict(data).camera.dropout == 0.0


def test_the_fov_margin_narrows_only_the_controllers_cone_and_is_bounded_by_it():
    import math

    from pnmpc.sim.scenario_records import ControllerConfig

    sc = Scenario.load("increasing-speed")
    alpha = sc.platform.sensor.fov_half_angle
    ctrl = ControllerConfig(fov_margin_deg=6.0).controller_platform(sc.platform)
    assert ctrl.sensor.fov_half_angle == pytest.approx(alpha - math.radians(6.0), abs=1e-15)
    np.testing.assert_array_equal(ctrl.sensor.rotation, sc.platform.sensor.rotation)
    assert ctrl.mass == sc.platform.mass and ControllerConfig().controller_platform(sc.platform) is sc.platform
    text = (resources.files("pnmpc") / "scenarios" / "increasing-speed.yaml").read_text()
    limit = math.degrees(alpha) - 5.0
    ok = Scenario.from_yaml_text(text.replace("horizon_steps: 20", "horizon_steps: 20\n  fov_margin_deg: 6"), "m.yaml")
    assert ok.controller.fov_margin_deg == 6.0
    for bad, reason in ((f"{limit + 0.5:g}", f"must be in [0, {limit:.4g}] deg"), ("-1", "must be")):
        with pytest.raises(ScenarioError) as err:
            Scenario.from_yaml_text(
                text.replace("horizon_steps: 20", f"horizon_steps: 20\n  fov_margin_deg: {bad}"), "m.yaml"
            )
        msg = str(err.value)
        assert msg.startswith("m.yaml") and "controller.fov_margin_deg" in msg and reason in msg and "\n" not in msg
    with pytest.raises(ScenarioError, match=r"controller\.fov_margin_deg"):
        dataclasses.replace(ok, controller=ControllerConfig(fov_margin_deg=36.0)).with_overrides(platform="quad_x")
    with pytest.raises(ScenarioError, match=r"must be in \[0, 35\] deg for platform 'quad_x'"):
        ControllerConfig(fov_margin_deg=36.0).controller_platform(sc.platform)  # the API refuses it too


def test_a_bad_compile_flags_variable_is_not_blamed_on_a_scenario_key(monkeypatch):
    """$PNMPC_COMPILE_FLAGS is checked where the solver is built, under its own name (not as controller.input_bounds)."""
    from pnmpc import NMPC, Platform
    from pnmpc.errors import ControllerArgumentError
    from pnmpc.options import COMPILE_FLAGS_ENV

    monkeypatch.setenv(COMPILE_FLAGS_ENV, "-O2 $(touch x)")
    scenario = Scenario.load("increasing-speed")  # the file is fine
    assert scenario.controller.input_bounds.value == "motor_torque"
    with pytest.raises(ControllerArgumentError, match=f"^environment variable {COMPILE_FLAGS_ENV} must be"):
        NMPC(Platform.preset("quad_x"))


def test_a_run_of_fewer_than_two_control_steps_is_refused():
    from pnmpc._bounds import MIN_RUN_STEPS

    base = Scenario.load("flight")
    period = 1.0 / base.control_rate_hz
    assert base.with_overrides(duration=MIN_RUN_STEPS * period).n_steps == MIN_RUN_STEPS
    for short in (0.2 * period, period, 1.5 * period):  # a part of one, one step (the case fixed), and round(1.5) = 2
        with pytest.raises(ScenarioError, match=r"control steps; at least 2 \(duration_s >= 0\.01 s at 200 Hz\)"):
            base.with_overrides(duration=short)
    text = (resources.files("pnmpc") / "scenarios" / "flight.yaml").read_text()
    text = text.replace("duration_s: 30.0", "duration_s: 0.001")
    with pytest.raises(ScenarioError, match=r"key 'duration_s'.*at least 2"):
        Scenario.from_yaml_text(text, source="short.yaml")
