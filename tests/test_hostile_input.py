"""Hostile input (issue 11): every bad file or argument is a typed error with a short message, quickly.

Classes: undecodable or unreadable files and pathological YAML (1), alias bombs
and huge values in messages (2), extreme numbers (3), run lengths (4), index and
output-folder errors (5), interrupts (6) and option records (7).  The fuzzing of
the platform and scenario parsers (8) is in ``test_fuzz_parsers.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from input_cases import PRESETS, scenario_dict, set_path, short_one_line
from pnmpc import Platform, PnmpcError
from pnmpc._yaml_io import MAX_YAML_BYTES
from pnmpc.cli import main
from pnmpc.errors import ControllerArgumentError, LogFormatError, PlatformError, ScenarioError, short_repr
from pnmpc.options import CBetaWeightLaw, CostWeights
from pnmpc.sim import LogColumns, RunLog, Scenario, read_log
from pnmpc.sim.log import LOG_CHUNK_ROWS

QUAD_TEXT = (PRESETS / "quad_x.yaml").read_text()


def quad_dict() -> dict:
    return yaml.safe_load(QUAD_TEXT)


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("pnmpc: error: ")
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0], lines[0]
    short_one_line(lines[0])


def billion_laughs_yaml(levels: int = 9) -> str:
    """``&l0 [lol x 9]``, then each level 9 aliases of the previous: 9**levels leaves."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels + 1):
        lines.append(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]")
    return "\n".join(lines) + "\n"


def billion_laughs_object(levels: int = 9):
    """The structure a YAML alias bomb constructs to: shared lists, 9**levels leaves."""
    node = ["lol"] * 9
    for _ in range(levels):
        node = [node] * 9
    return node


# ===================================================================== class 1: files and YAML structure
@pytest.mark.parametrize("kind", ["platform", "scenario"])
def test_invalid_utf8_file_is_a_typed_error_naming_the_offset(tmp_path, kind):
    path = tmp_path / f"{kind}.yaml"
    path.write_bytes(b"name: caf\xe9\nmass: 1.0\n")
    error = PlatformError if kind == "platform" else ScenarioError
    with pytest.raises(error) as info:
        Platform.from_yaml(path) if kind == "platform" else Scenario.load(path)
    msg = str(info.value)
    assert str(path) in msg and "UTF-8" in msg and "offset 9" in msg
    short_one_line(msg)


def test_invalid_utf8_yaml_bytes_given_as_text():
    with pytest.raises(PlatformError, match="UTF-8"):
        Platform.from_yaml_text(b"name: \xff\xfe\n")
    with pytest.raises(ScenarioError, match="UTF-8"):
        Scenario.from_yaml_text(b"\x80")


def test_invalid_utf8_log_is_a_log_format_error_and_compare_exits_2(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.csv").write_bytes(b"t,px\n0.0,\xff\n")
    with pytest.raises(LogFormatError, match="UTF-8"):
        read_log(run / "log.csv")
    assert issubclass(LogFormatError, ValueError) and issubclass(LogFormatError, PnmpcError)
    code, _, err = cli(capsys, "compare", run, run)
    assert_one_line_error(code, err, "log.csv", "UTF-8")


@pytest.mark.parametrize(
    "content, fragment",
    [
        (b"", "empty log"),
        (b"a,b\n1,2\n", "no column 't'"),
        (b"t,px,py,pz,ref_px,ref_py,ref_pz,roll,pitch,yaw\n0,a,0,0,0,0,0,0,0,0\n", "not numbers"),
        (b'"' + b"x" * 200_000 + b'"\n', "CSV"),
        (b"t,px,py,pz,ref_px,ref_py,ref_pz,roll,pitch,yaw\n0,1e308,0,0,inf,0,0,0,0,0\n", "beyond"),
    ],
)
def test_compare_of_a_malformed_log_is_one_line(tmp_path, capsys, content, fragment):
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.csv").write_bytes(content)
    code, _, err = cli(capsys, "compare", run, run)
    assert_one_line_error(code, err, fragment)


@pytest.mark.parametrize(
    "summary", [b"\xff", b"[" * 100_000, b"[1, 2]", b'{"platform": [1, 2], "tracking_rms_3d_m": "x"}']
)
def test_compare_with_a_hostile_summary_json(tmp_path, capsys, summary):
    run = tmp_path / "run"
    run.mkdir()
    cols = "t,px,py,pz,ref_px,ref_py,ref_pz,roll,pitch,yaw"
    (run / "log.csv").write_text(cols + "\n" + "\n".join(",".join(["0.1"] * 10) for _ in range(3)) + "\n")
    (run / "summary.json").write_bytes(summary)
    code, out, err = cli(capsys, "compare", run, run, "--out", tmp_path / "cmp.png")
    if code == 0:  # a well-formed object with odd values: plotted, the odd values shown as n/a
        assert "n/a" in out
    else:
        assert_one_line_error(code, err, "summary.json")


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("? [1, 2]\n: 3\n", "a list cannot be a key"),
        ("? {a: 1}\n: 3\n", "a mapping cannot be a key"),
        ("name: x\nmass: {[1]: 2}\n", "a list cannot be a key"),
        ("? !!set {a}\n: 1\n", "cannot be a key"),
        ("name: " + "[" * 20_000, "nested more than"),
        ("name: " + "{a: " * 5_000, "nested more than"),
        ("name: &a [*a]\n", "recursive alias"),
        ("mass: " + "1" * 5000 + "\n", "integer literal"),
        ("mass: 2001-13-45\n", "cannot convert"),
        ("mass: \x00\n", "unacceptable character"),
    ],
)
def test_pathological_yaml_is_refused_with_a_position(text, fragment):
    for parse, error in ((Platform.from_yaml_text, PlatformError), (Scenario.from_yaml_text, ScenarioError)):
        t0 = time.perf_counter()
        with pytest.raises(error) as info:
            parse(text, source="hostile.yaml")
        assert time.perf_counter() - t0 < 2.0
        msg = str(info.value)
        assert msg.startswith("hostile.yaml: ") and fragment in msg, msg
        short_one_line(msg)


@pytest.mark.parametrize("kind", ["platform", "scenario"])
def test_dev_zero_a_fifo_and_a_huge_file_are_refused_at_once(tmp_path, kind):
    error = PlatformError if kind == "platform" else ScenarioError
    load = Platform.from_yaml if kind == "platform" else Scenario.load
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    huge = tmp_path / "huge.yaml"
    with open(huge, "wb") as fh:  # sparse: 8 MiB of NUL bytes
        fh.truncate(8 * MAX_YAML_BYTES)
    for path, fragment in (
        ("/dev/zero", "not a regular file"),
        (fifo, "not a regular file"),
        (huge, "too large"),
        (tmp_path, "Is a directory"),
    ):
        t0 = time.perf_counter()
        with pytest.raises(error) as info:
            load(path)
        assert time.perf_counter() - t0 < 2.0
        assert str(path) in str(info.value) and fragment in str(info.value), str(info.value)


def test_dev_zero_as_a_log_and_on_the_command_line(tmp_path, capsys):
    with pytest.raises(LogFormatError, match="not a regular file"):
        read_log("/dev/zero")
    code, _, err = cli(capsys, "platform", "show", "/dev/zero")
    assert_one_line_error(code, err, "/dev/zero", "not a regular file")
    code, _, err = cli(capsys, "simulate", "/dev/zero", "--quiet")
    assert_one_line_error(code, err, "/dev/zero", "not a regular file")


def test_unusable_file_names_are_typed_errors(tmp_path):
    long_name = "x" * 5000
    with pytest.raises(PlatformError):
        Platform.from_spec(long_name)
    with pytest.raises(ScenarioError):
        Scenario.load(long_name)
    for spec in ("a\0b", "~no_such_user_pnmpc/p.yaml", long_name):
        data = set_path(scenario_dict(), ["platform"], spec)
        with pytest.raises(ScenarioError, match="'platform'") as info:
            Scenario.from_dict(data, source="s.yaml")
        short_one_line(str(info.value))


# ===================================================================== class 2: aliases, huge values in messages
def test_billion_laughs_yaml_is_refused_at_load_quickly():
    text = billion_laughs_yaml() + QUAD_TEXT.replace("mass: 1.0", "mass: *l9")
    for parse, error in ((Platform.from_yaml_text, PlatformError), (Scenario.from_yaml_text, ScenarioError)):
        t0 = time.perf_counter()
        with pytest.raises(error, match="expands to more than"):
            parse(text)
        assert time.perf_counter() - t0 < 2.0


def test_small_alias_sharing_still_loads():
    text = (
        QUAD_TEXT.replace("propeller:", "propeller: &prop")
        .replace(
            "  - {position: [ 0.120,  0.120, 0.0], axis: [0, 0, 1], spin:  1}",
            "  - {position: &p [ 0.120,  0.120, 0.0], axis: &z [0, 0, 1], spin:  1}",
        )
        .replace("axis: [0, 0, 1], spin: -1}", "axis: *z, spin: -1}")
    )
    assert Platform.from_yaml_text(text) == Platform.preset("quad_x")


@pytest.mark.parametrize(
    "path",
    [
        ("mass",),
        ("inertia",),
        ("rotors", 0, "position"),
        ("rotors", 1, "spin"),
        ("name",),
        ("sensor", "fov_half_angle_deg"),
        ("propeller", "speed_max"),
    ],
)
def test_an_alias_bomb_as_a_platform_value_is_summarised_not_expanded(path):
    data = set_path(quad_dict(), list(path), billion_laughs_object())
    t0 = time.perf_counter()
    with pytest.raises(PlatformError) as info:
        Platform.from_dict(data, source="bomb.yaml")
    assert time.perf_counter() - t0 < 1.0
    msg = str(info.value)
    assert "bomb.yaml" in msg
    short_one_line(msg)


@pytest.mark.parametrize(
    "path",
    [
        ("duration_s",),
        ("platform",),
        ("features",),
        ("features", 0),
        ("features", 0, "motion"),
        ("features", 0, "start"),
        ("reference", "type"),
        ("reference", "offset"),
        ("controller", "input_bounds"),
        ("camera", "rate_hz"),
        ("name",),
        ("description",),
        ("seed",),
    ],
)
def test_an_alias_bomb_as_a_scenario_value_is_summarised_not_expanded(path):
    data = set_path(scenario_dict(), list(path), billion_laughs_object())
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data, source="bomb.yaml")
    assert time.perf_counter() - t0 < 1.0
    short_one_line(str(info.value))


def test_short_repr_is_bounded_for_every_kind_of_value():
    recursive: list = []
    recursive.append(recursive)
    looped: dict = {}
    looped["self"] = looped
    values = [
        billion_laughs_object(),
        recursive,
        looped,
        "x" * 10**6,
        b"\xff" * 10**6,
        10**4000,
        -(10**400),
        {str(i): i for i in range(10**4)},
        set(range(10**4)),
        np.zeros((1000, 1000)),
        object(),
    ]
    for v in values:
        t0 = time.perf_counter()
        text = short_repr(v)
        assert time.perf_counter() - t0 < 0.05
        assert len(text) <= 70, text
    assert short_repr(10**400) == "<integer of about 401 digits>"
    assert short_repr([0.1, "a", 0.0]) == "[0.1, 'a', 0.0]"
    assert short_repr(np.float64(2.5)) == "2.5"
    assert "(list of 9 items)" in short_repr(billion_laughs_object())


def test_unknown_and_duplicate_keys_are_shown_truncated():
    data = quad_dict()
    data["k" * 10**5] = 1
    with pytest.raises(PlatformError, match="unknown key") as info:
        Platform.from_dict(data)
    short_one_line(str(info.value))
    with pytest.raises(PlatformError, match="duplicate key") as info:
        Platform.from_yaml_text(f"? {'d' * 10**5}\n: 1\n? {'d' * 10**5}\n: 2\n")
    short_one_line(str(info.value))


# ===================================================================== class 3: extreme numbers
PLATFORM_EXTREMES = [
    (("mass",), 1e308, "mass", "kg"),
    (("mass",), 10**400, "mass", "kg"),
    (("mass",), 1e-300, "mass", "kg"),
    (("mass",), float("nan"), "mass", "kg"),
    (("gravity",), 1e308, "gravity", "m/s^2"),
    (("inertia",), [1e308, 1.0, 1.0], "inertia[0]", "kg m^2"),
    (("inertia",), [1e-300, 1e-300, 1e-300], "inertia", "kg m^2"),
    (("propeller", "thrust_coefficient"), 1e308, "propeller.thrust_coefficient", "N/(rad/s)^2"),
    (("propeller", "thrust_coefficient"), 10**400, "propeller.thrust_coefficient", "N/(rad/s)^2"),
    (("propeller", "drag_coefficient"), 1e308, "propeller.drag_coefficient", "N m/(rad/s)^2"),
    (("propeller", "rotor_inertia"), 1e308, "propeller.rotor_inertia", "kg m^2"),
    (("propeller", "speed_max"), 1e308, "propeller.speed_max", "rad/s"),
    (("propeller", "torque_max"), 1e308, "propeller.torque_max", "N m"),
    (("rotors", 0, "position"), [1e308, 0.12, 0.0], "rotors[0].position[0]", "m"),
    (("rotors", 2, "position"), [0.0, 11.0, 0.0], "rotors[2].position[1]", "m"),
    (("rotors", 1, "axis"), [1e308, 1e308, 0.0], "rotors[1].axis[0]", ""),
    (("rotors", 1, "speed_min"), -1.0, "rotors[1].speed_min", "rad/s"),
    (("sensor", "position"), [0.0, 0.0, 1e308], "sensor.position[2]", "m"),
    (("sensor", "rotation_rpy_deg"), [1e308, 0, 0], "sensor.rotation_rpy_deg[0]", "deg"),
    (("sensor", "fov_half_angle_deg"), 10**400, "sensor.fov_half_angle_deg", "(0, 90) deg"),
    (("sensor", "intrinsics", "width"), 10**400, "sensor.intrinsics.width", "px"),
    (("sensor", "intrinsics", "fx"), 1e308, "sensor.intrinsics.fx", "px"),
]


@pytest.mark.parametrize(
    "path, value, key, unit", PLATFORM_EXTREMES, ids=[c[2] + "=" + short_repr(c[1], 20) for c in PLATFORM_EXTREMES]
)
def test_extreme_platform_numbers_are_refused_with_key_range_and_unit(tmp_path, path, value, key, unit):
    data = set_path(quad_dict(), list(path), value)
    file = tmp_path / "extreme.yaml"
    file.write_text(
        yaml.safe_dump(data)
        if not isinstance(value, int) or abs(value) < 1e300
        else yaml.safe_dump(set_path(quad_dict(), list(path), 0)).replace(f"{path[-1]}: 0", f"{path[-1]}: {value}")
    )
    t0 = time.perf_counter()
    for load in (lambda: Platform.from_yaml(file), lambda: Platform.from_dict(data, source=str(file))):
        with pytest.raises(PlatformError) as info:
            load()
        msg = str(info.value)
        assert str(file) in msg and f"'{key}'" in msg and unit in msg, msg
        assert "must" in msg
        short_one_line(msg)
    assert time.perf_counter() - t0 < 2.0  # never a hang in LAPACK


def test_too_many_rotors():
    data = quad_dict()
    data["rotors"] = data["rotors"] * 20
    with pytest.raises(PlatformError, match="at most 64 rotors"):
        Platform.from_dict(data)


SCENARIO_EXTREMES = [
    (("camera", "rate_hz"), 1e308, "camera.rate_hz", "Hz"),
    (("camera", "latency_s"), 10**400, "camera.latency_s", "s"),
    (("camera", "pixel_noise"), 1e308, "camera.pixel_noise", "px"),
    (("camera", "tag_size_m"), 1e-300, "camera.tag_size_m", "m"),
    (("features", 0, "speed_end_mps"), 1e308, "features[0].speed_end_mps", "m/s"),
    (("features", 0, "start"), [1e308, 0, 0], "features[0].start[0]", "m"),
    (("features", 0, "ramp_time_s"), 10**400, "features[0].ramp_time_s", "s"),
    (("reference", "offset"), [0, 0, 1e308], "reference.offset[2]", "m"),
    (("reference", "yaw"), 1e308, "reference.yaw", "rad"),
    (("controller", "horizon_s"), 1e308, "controller.horizon_s", "s"),
    (("controller", "horizon_steps"), 10**400, "controller.horizon_steps", "steps"),
    (("controller", "slack_l1"), 1e308, "controller.slack_l1", "1e+09"),
    (("seed",), 10**400, "seed", "integer"),
    (("initial",), {"position": [0, 0, 1e308]}, "initial.position[2]", "m"),
    (("initial",), {"velocity": [1e3, 0, 0]}, "initial.velocity[0]", "m/s"),
    (("predictor",), {"process_noise": 1e308}, "predictor.process_noise", "m^2/s"),
    (("predictor",), {"preview_s": 1e308}, "predictor.preview_s", "s"),
    (("plant",), {"substep_s": 1e-300}, "plant.substep_s", "s"),
    (("plant",), {"mass_scale": 1e308}, "plant.mass_scale", "[0.1, 10]"),
    (("plant",), {"linear_drag": 1e308}, "plant.linear_drag", "N s/m"),
    (("plant",), {"gust": {"start_s": 1.0, "duration_s": 1e308, "force": [1, 0, 0]}}, "plant.gust.duration_s", "s"),
    (("plant",), {"gust": {"start_s": 1.0, "duration_s": 1.0, "force": [1e308, 0, 0]}}, "plant.gust.force[0]", "N"),
    (("plant",), {"estimate_noise": {"thrust": 1e308}}, "plant.estimate_noise.thrust", "N"),
    (("plant",), {"estimate_noise": {"attitude": 1e308}}, "plant.estimate_noise.attitude", "rad"),
]


@pytest.mark.parametrize("path, value, key, fragment", SCENARIO_EXTREMES, ids=[c[2] for c in SCENARIO_EXTREMES])
def test_extreme_scenario_numbers_are_refused_with_key_range_and_unit(path, value, key, fragment):
    data = set_path(scenario_dict(), list(path), value)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data, source="extreme.yaml")
    msg = str(info.value)
    assert msg.startswith("extreme.yaml: ") and f"'{key}'" in msg and fragment in msg, msg
    short_one_line(msg)


def test_big_int_literal_in_a_scenario_file(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump(scenario_dict()).replace("duration_s: 2.0", "duration_s: 1" + "0" * 400))
    with pytest.raises(ScenarioError, match=r"'duration_s': must be in \(0, 3600\] s, got <integer of about 401"):
        Scenario.load(path)


# ===================================================================== class 4: run length
@pytest.mark.parametrize(
    "changes, key, fragment",
    [
        ({"duration_s": 1e9}, "duration_s", "(0, 3600] s"),
        ({"control_rate_hz": 1e9}, "control_rate_hz", "[10, 2000] Hz"),
        ({"control_rate_hz": 1}, "control_rate_hz", "[10, 2000] Hz"),
        (
            {"duration_s": 3600, "control_rate_hz": 2000, "controller": {"horizon_steps": 20, "horizon_s": 0.01}},
            "duration_s",
            "at most 1000000",
        ),
    ],
)
def test_run_length_is_bounded(changes, key, fragment):
    data = scenario_dict()
    data.update(changes)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data, source="long.yaml")
    assert f"'{key}'" in str(info.value) and fragment in str(info.value), str(info.value)


def test_duration_override_is_bounded(capsys):
    sc = Scenario.load("flight")
    for bad in (1e9, 10**400, float("inf"), 3601.0):
        with pytest.raises(ScenarioError, match="duration"):
            sc.with_overrides(duration=bad)
    assert sc.with_overrides(duration=3600.0).duration_s == 3600.0
    code, _, err = cli(capsys, "simulate", "flight", "--duration", "1e9", "--quiet")
    assert_one_line_error(code, err, "--duration", "(0, 3600] s")


def test_run_log_grows_in_chunks_and_keeps_every_row():
    columns = LogColumns(4, 1)
    log = RunLog(columns, 10**12)  # a terabyte-sized run must not be preallocated
    assert sum(b.nbytes for b in log._blocks) <= LOG_CHUNK_ROWS * len(columns.numeric) * 8
    n = LOG_CHUNK_ROWS * 2 + 7
    for k in range(n):
        row = log.new_row()
        row[columns.index["t"]] = k
        log.append(row, "ok", "none")
    arrays = log.arrays()
    assert len(arrays["t"]) == n and np.array_equal(arrays["t"], np.arange(n))
    assert len(arrays["status"]) == n
    assert len(RunLog(columns, 0).arrays()["t"]) == 0


# ===================================================================== class 5: index and output folder
@pytest.mark.parametrize("feature", [1, -1, 10**400, True, "0"])
def test_reference_feature_out_of_range_names_the_key_and_range(feature):
    data = scenario_dict()
    data["reference"]["feature"] = feature
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data, source="ref.yaml")
    msg = str(info.value)
    assert "'reference.feature'" in msg and "[0, 0]" in msg, msg
    short_one_line(msg)


def test_reference_feature_in_range_is_accepted():
    data = scenario_dict()
    data["features"].append({"motion": "static", "position": [0.2, 0, 0]})
    data["reference"]["feature"] = 1
    assert Scenario.from_dict(data).reference.generator.feature == 1


def test_out_naming_an_existing_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("not a folder")
    code, _, err = cli(capsys, "simulate", "flight", "--duration", "0.1", "--out", target, "--quiet")
    assert_one_line_error(code, err, str(target), "not a directory")
    code, _, err = cli(capsys, "simulate", "flight", "--duration", "0.1", "--out", target / "sub", "--quiet")
    assert_one_line_error(code, err, str(target / "sub"), "Not a directory")
    assert target.read_text() == "not a folder"


# ===================================================================== class 6: interrupts
def test_interrupt_during_the_solver_build_does_not_point_to_a_missing_log(tmp_path, capsys, monkeypatch):
    import pnmpc.sim

    def fake_simulate(scenario, out_dir, progress):  # interrupted while building the solver
        raise KeyboardInterrupt

    monkeypatch.setattr(pnmpc.sim, "simulate", fake_simulate)
    out = tmp_path / "run"
    code, _, err = cli(capsys, "simulate", "flight", "--out", out, "--quiet")
    assert code == 130
    assert not (out / "log.csv").exists()
    assert "nothing was logged" in err and "acados.log" in err and "log.csv" not in err, err


def test_interrupt_during_the_run_points_to_the_partial_log(tmp_path, capsys, monkeypatch):
    import pnmpc.sim

    def fake_simulate(scenario, out_dir, progress):
        (Path(out_dir) / "log.csv").write_text("t\n0\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(pnmpc.sim, "simulate", fake_simulate)
    out = tmp_path / "run"
    code, _, err = cli(capsys, "simulate", "flight", "--out", out, "--quiet")
    assert code == 130 and f"the partial log is in {out / 'log.csv'}" in err


def test_second_sigint_in_process_still_exits_130(tmp_path, capsys, monkeypatch):
    import pnmpc.sim

    def fake_simulate(scenario, out_dir, progress):
        (Path(out_dir) / "log.csv").write_text("t\n0\n")
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the first SIGINT interrupts this
        finally:  # the run closes its log; a second Ctrl-C arrives meanwhile
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            (Path(out_dir) / "summary.json").write_text("{}")

    monkeypatch.setattr(pnmpc.sim, "simulate", fake_simulate)
    before = signal.getsignal(signal.SIGINT)
    code, _, err = cli(capsys, "simulate", "flight", "--out", tmp_path / "run", "--quiet")
    assert code == 130, err
    assert (tmp_path / "run" / "summary.json").is_file()  # the cleanup was not cut short
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored


_CHILD = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    import pnmpc.sim
    from pnmpc.cli import main

    def fake_simulate(scenario, out_dir, progress):
        log = Path(out_dir) / "log.csv"
        swallow = os.environ.get("SWALLOW") == "1"
        try:
            # inside the try: the parent signals once this exists, and the summary below must follow
            log.write_text("t\\n")
            while True:  # the control loop
                try:
                    time.sleep(0.01)
                except KeyboardInterrupt:  # as when it hits Python code called back from C
                    if not swallow:
                        raise
                    swallow = False
                    Path(out_dir, "swallowed").write_text("")
        finally:  # closing the log and writing the summary takes a while
            t0 = time.time()
            while time.time() - t0 < 0.3:
                pass
            (Path(out_dir) / "summary.json").write_text("{}")

    pnmpc.sim.simulate = fake_simulate
    sys.argv = ["pnmpc", "simulate", "flight", "--quiet", "--out", sys.argv[1]]
    sys.exit(main())  # as the pnmpc command does
""")


def _run_child(out: Path, gaps: list[float], swallow: bool = False, sig: int = signal.SIGINT) -> tuple[int, str]:
    env = {**os.environ, "SWALLOW": "1" if swallow else "0"}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(out)], stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.time() + 60
        while not (out / "log.csv").exists():
            assert time.time() < deadline and proc.poll() is None, "the child did not start"
            time.sleep(0.02)
        for gap in gaps:
            proc.send_signal(sig)
            time.sleep(gap)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


@pytest.mark.parametrize("gap_s", [0.0, 0.02, 0.1, 0.4])
def test_two_quick_sigints_exit_130_not_by_the_signal(tmp_path, gap_s):
    out = tmp_path / "run"
    code, err = _run_child(out, [gap_s, 0.0])
    assert code == 130, (code, err)
    assert "Traceback" not in err and "the partial log is in" in err, err
    assert (out / "summary.json").is_file()  # the second Ctrl-C did not cut the cleanup short


def test_sigterm_closes_the_run_like_ctrl_c(tmp_path):
    """timeout, kill and a batch scheduler's time limit send SIGTERM: the log is closed and the summary written."""
    out = tmp_path / "run"
    code, err = _run_child(out, [0.0], sig=signal.SIGTERM)
    assert code == 130, (code, err)
    assert "Traceback" not in err and "the partial log is in" in err, err
    assert (out / "summary.json").is_file()


def test_a_swallowed_interrupt_is_repeated_by_a_later_sigint(tmp_path):
    out = tmp_path / "run"
    code, err = _run_child(out, [1.5, 0.0], swallow=True)
    assert (out / "swallowed").is_file()
    assert code == 130, (code, err)
    assert "Traceback" not in err


# ===================================================================== class 7: option records
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"position": "abc"}, "position"),
        ({"position": (1.0, float("nan"), 1.0)}, "position[1]"),
        ({"velocity": (-1.0, 0.0, 0.0)}, "velocity[0]"),
        ({"attitude": (1.0, 1.0)}, "attitude"),
        ({"angular_rate": [1, 1, 10**400]}, "angular_rate[2]"),
        ({"input_rate": 0.0}, "input_rate"),
        ({"input_rate": "tiny"}, "input_rate"),
        ({"terminal_scale": -1.0}, "terminal_scale"),
        ({"terminal_scale": float("inf")}, "terminal_scale"),
        ({"acceleration": billion_laughs_object()}, "acceleration"),
    ],
)
def test_cost_weights_validate_themselves(kwargs, field):
    with pytest.raises(ControllerArgumentError) as info:
        CostWeights(**kwargs)
    err = info.value
    assert err.field == field and str(err).startswith(f"CostWeights.{field}: ")
    short_one_line(str(err))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"low": -1.0}, "low"),
        ({"low": 500.0, "high": 400.0}, "low"),
        ({"high": float("nan")}, "high"),
        ({"high": "a lot"}, "high"),
        ({"high_until_fraction": 0.9}, "high_until_fraction"),
        ({"low_from_fraction": 1.5}, "low_from_fraction"),
        ({"high_until_fraction": -0.1}, "high_until_fraction"),
    ],
)
def test_c_beta_weight_law_validates_itself(kwargs, field):
    with pytest.raises(ControllerArgumentError) as info:
        CBetaWeightLaw(**kwargs)
    assert info.value.field == field and str(info.value).startswith(f"CBetaWeightLaw.{field}: ")


def test_records_normalise_to_floats_and_stay_hashable():
    w = CostWeights(position=[1, 2, 3], input_rate=np.float64(1e-3))
    assert w.position == (1.0, 2.0, 3.0) and isinstance(w.input_rate, float)
    assert hash(w) == hash(CostWeights(position=(1.0, 2.0, 3.0), input_rate=1e-3))
    assert CBetaWeightLaw(low=1, high=2) == CBetaWeightLaw(low=1.0, high=2.0)


def test_scenario_parser_reports_the_record_checks_with_file_and_key(tmp_path):
    path = tmp_path / "w.yaml"
    data = scenario_dict()
    data["controller"]["weights"] = {"position": [1, ".nan", 1]}
    path.write_text(yaml.safe_dump(data).replace("'.nan'", ".nan"))
    with pytest.raises(ScenarioError, match=r"key 'controller.weights.position\[1\]': must be a finite number"):
        Scenario.load(path)
    data = scenario_dict()
    data["controller"]["c_beta_weight"] = {"low": 10, "high": 1}
    with pytest.raises(ScenarioError, match=r"key 'controller.c_beta_weight.low': must be <= high"):
        Scenario.from_dict(data, source="w.yaml")
