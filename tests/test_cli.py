"""Tests of the ``pnmpc`` command line (pnmpc.cli)."""

from __future__ import annotations

import json
import sys
import types

import pytest
import yaml

from pnmpc.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("pnmpc: error: ")
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0]


@pytest.mark.parametrize("preset, rank", [("quad_x", 4), ("hex_tilted", 6)])
def test_platform_show_prints_the_rank(capsys, preset, rank):
    code, out, _ = run(capsys, "platform", "show", preset)
    assert code == 0
    assert f"rank(G) = {rank}" in out
    assert "hover forces" in out and "thrust-to-weight" in out


def test_platform_show_of_a_bad_file_is_one_line_and_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nmass: 1.0\ninertia: [1, 1, 1]\nrotors: []\nsensor: {}\npropeller: {}\nwings: 2\n")
    code, _, err = run(capsys, "platform", "show", str(bad))
    assert_one_line_error(code, err, "bad.yaml", "wings")


def test_platform_show_of_a_missing_file(capsys):
    code, _, err = run(capsys, "platform", "show", "/no/such/platform.yaml")
    assert_one_line_error(code, err, "/no/such/platform.yaml")


def test_scenarios_lists_the_three_builtins(capsys):
    code, out, _ = run(capsys, "scenarios")
    assert code == 0
    names = [line.split()[0] for line in out.strip().splitlines()]
    assert {"increasing-speed", "circle-hover", "flight"} <= set(names)
    assert all(len(line.split(None, 1)) == 2 for line in out.strip().splitlines())  # each has a description


def test_simulate_with_a_bad_scenario_file_is_one_line(capsys, tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "mine",
                "platform": "quad_x",
                "duration_s": 1.0,
                "control_rate_hz": -5,
                "features": [{"motion": "static", "position": [0, 0, 0]}],
                "reference": {"type": "hover", "position": [0, 0, 1.5]},
            }
        )
    )
    code, _, err = run(capsys, "simulate", str(path), "--quiet")
    assert_one_line_error(code, err, "mine.yaml", "control_rate_hz")


def test_simulate_unknown_scenario_and_bad_options(capsys):
    code, _, err = run(capsys, "simulate", "no-such-scenario")
    assert_one_line_error(code, err, "no-such-scenario", "increasing-speed")
    code, _, err = run(capsys, "simulate", "flight", "--duration", "soon")
    assert_one_line_error(code, err, "--duration")
    code, _, err = run(capsys, "simulate", "flight", "--platform", "no_such.yaml")
    assert_one_line_error(code, err, "no_such.yaml")
    code, _, err = run(capsys, "frobnicate")
    assert_one_line_error(code, err, "frobnicate")


def test_simulate_writes_log_summary_and_plots_and_compare_overlays(capsys, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = run(
        capsys, "simulate", "increasing-speed", "--duration", "0.5", "--seed", "3", "--out", str(out), "--quiet"
    )
    assert code == 0, err
    assert err == ""  # --quiet: no progress bar
    for name in ("log.csv", "summary.json", "tracking.png", "timing.png"):
        assert (out / name).is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 3 and summary["steps"] == 100 and summary["status"] == "completed"
    assert "min c_beta" in stdout and str(out / "tracking.png") in stdout
    assert len(stdout.splitlines()) <= 24  # one screen

    png = tmp_path / "cmp.png"
    code, stdout, _ = run(capsys, "compare", str(out), str(out), "--out", str(png))
    assert code == 0 and png.stat().st_size > 20_000
    assert str(png) in stdout
    code, _, err = run(capsys, "compare", str(out), str(tmp_path / "nothing"))
    assert_one_line_error(code, err, "nothing")


def test_bench_dispatches_to_pnmpc_bench(monkeypatch):
    seen = {}
    fake = types.ModuleType("pnmpc.bench")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 0
    monkeypatch.setitem(sys.modules, "pnmpc.bench", fake)
    import pnmpc

    monkeypatch.setattr(pnmpc, "bench", fake, raising=False)
    assert main(["bench", "--json", "x.json"]) == 0
    assert seen["argv"] == ["--json", "x.json"]


def test_c_stdout_goes_to_the_run_file_and_comes_back(tmp_path, capfd):
    """What C code prints on fd 1 (acados's QP messages) lands in the file, not on the terminal."""
    import ctypes

    from pnmpc import solver_messages_to as c_stdout_to  # the public name

    libc = ctypes.CDLL(None)
    path = tmp_path / "acados.log"
    libc.printf(b"before\n")  # buffered by C's stdio (fd 1 is not a terminal here): must not land in the file
    with c_stdout_to(path):
        libc.printf(b"QP solver returned error status 3\n")  # no fflush: the redirection must flush it
    libc.printf(b"after\n")
    libc.fflush(None)
    assert path.read_text() == "QP solver returned error status 3\n"
    assert capfd.readouterr().out == "before\nafter\n"
    with c_stdout_to(tmp_path / "missing" / "acados.log"):  # cannot be opened: nothing redirected
        libc.printf(b"kept\n")
    libc.fflush(None)
    assert capfd.readouterr().out == "kept\n"


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--features", "0"], "--features: must be an integer in [1, 16], got 0"),
        (["--steps", "0"], "--steps: must be an integer in [100, 100000], got 0"),
        (["--steps", "many"], "got 'many'"),
        (["--horizon-steps", "1"], "horizon_steps must be an integer in [2, 500]"),
        (["--input-bounds", "constant", "--input-variable", "motor_torque"], "needs input_variable"),
        (["--platform", "no-such-platform.yaml"], "no-such-platform.yaml"),
    ],
)
def test_bench_refuses_bad_arguments_in_one_line(capsys, args, fragment):
    code, _, err = run(capsys, "bench", *args)
    assert_one_line_error(code, err, "bench: ", fragment)


def test_a_reused_out_folder_shows_only_the_new_run(tmp_path, capsys):
    """An earlier run's video, pages and solver messages do not stay beside a new run's log."""
    out = tmp_path / "run"
    out.mkdir()
    for name in ("video.mp4", "tracking.png", "timing.png"):
        (out / name).write_bytes(b"an earlier run's")
    (out / "acados.log").write_text("QP messages of an earlier run\n")
    (out / "notes.txt").write_text("mine")
    code, _, err = run(capsys, "simulate", "flight", "--duration", "0.1", "--quiet", "--out", str(out))
    assert code == 0, err
    assert not (out / "video.mp4").exists()  # this run made none
    for page in ("tracking.png", "timing.png"):  # drawn anew
        assert (out / page).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "earlier run" not in (out / "acados.log").read_text()
    assert (out / "notes.txt").read_text() == "mine"  # not pnmpc's: left alone
