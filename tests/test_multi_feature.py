"""Several features (P > 1) end to end: OCP, solver, closed loop, log, summary, plots, ``pnmpc compare``.

Closed-loop runs on quad_x with the controller of the built-in
``three-markers`` scenario:

* P = 2: two markers that start 0.2 m apart under the vehicle and move apart
  to 2 m (back and forth along x), the reference 1.0 m above their centroid;
  at 2 m apart the camera must be 1.0 / tan(40 deg) = 1.19 m above them, so
  the vehicle has to climb;
* P = 4: the corners of a 0.4 m square that circles as a rigid body
  (0.6 m radius, 1 m/s), the reference 0.8 m above its centre;
* ``three-markers`` shortened to 5 s (its first full spread is at 3.8 s), with
  and without perception.

Every c_beta is recomputed from the logged pose and the true feature with
``pnmpc.c_beta_from_pose``; the summary's per-feature figures are recomputed
from the log.
"""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import pytest
import yaml

from pnmpc import c_beta_from_pose
from pnmpc.cli import main
from pnmpc.errors import ScenarioError
from pnmpc.sim import FollowCentroidReference, LogColumns, ReferenceType, Scenario, read_log, simulate
from pnmpc.sim.plots import _c_beta, _feature_tracks, _figure

SETTLE_S = 0.5
BODY = ("px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz")


def _builtin(name: str) -> dict:
    return yaml.safe_load((resources.files("pnmpc") / "scenarios" / f"{name}.yaml").read_text())


def _scenario(name, features, offset, duration_s) -> Scenario:
    base = _builtin("three-markers")
    data = {
        "name": name,
        "platform": "quad_x",
        "duration_s": duration_s,
        "control_rate_hz": 200,
        "camera": base["camera"],
        "features": features,
        "reference": {"type": "follow_centroid", "offset": offset},
        "controller": base["controller"],
        "predictor": base["predictor"],
    }
    return Scenario.from_dict(data, source=f"test:{name}")


def two_markers_apart() -> Scenario:
    stroke = {"speed_start_mps": 0.8, "speed_end_mps": 0.8, "ramp_time_s": 0.0}
    features = [
        {"motion": "back_and_forth", "start": [-0.1, 0.0, 0.0], "end": [-1.0, 0.0, 0.0], **stroke},
        {"motion": "back_and_forth", "start": [0.1, 0.0, 0.0], "end": [1.0, 0.0, 0.0], **stroke},
    ]
    return _scenario("two-apart", features, [0.0, 0.0, 1.0], 3.5)


def square_corners() -> Scenario:
    corners = [(0.2, 0.2), (-0.2, 0.2), (-0.2, -0.2), (0.2, -0.2)]
    features = [{"motion": "circle", "center": [x - 0.6, y, 0.0], "radius": 0.6, "speed_mps": 1.0} for x, y in corners]
    return _scenario("square", features, [0.0, 0.0, 0.8], 3.0)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for P, make in ((2, two_markers_apart), (4, square_corners)):
        folder = tmp_path_factory.mktemp(f"p{P}")
        out[P] = simulate(make(), out_dir=folder, progress=False, plots=True)
    return out


@pytest.fixture(scope="module")
def three_markers():
    sc = Scenario.load("three-markers").with_overrides(duration=5.0)
    return {
        "perception": simulate(sc, progress=False, plots=False),
        "ablation": simulate(sc.with_overrides(perception=False), progress=False, plots=False),
    }


def _true_c_beta(result) -> np.ndarray:
    log, platform, P = result.log, result.scenario.platform, result.scenario.n_features
    n = platform.n_rotors
    K = len(log["t"])
    cb = np.empty((K, P))
    for k in range(K):
        x = np.array([log[c][k] for c in BODY] + [log[f"f{i + 1}"][k] for i in range(n)] + [0.0] * P)
        feats = np.array([[log[f"feat{j + 1}_{a}"][k] for a in "xyz"] + [0.0, 0.0, 0.0] for j in range(P)])
        cb[k] = c_beta_from_pose(platform, x, feats)
    return cb


def _cols(log, names) -> np.ndarray:
    return np.column_stack([log[c] for c in names])


# --------------------------------------------------------------------- the reference and the file keys
def test_follow_centroid_reference_is_the_mean_of_the_prediction_plus_offset():
    rng = np.random.default_rng(3)
    feats = rng.normal(size=(11, 3, 6))
    gen = FollowCentroidReference(offset=(0.1, -0.2, 1.5), yaw=0.3)
    ref = gen(np.linspace(0.0, 1.0, 11), feats)
    assert ref.shape == (11, 18)
    np.testing.assert_allclose(ref[:, 0:3], feats[:, :, 0:3].mean(axis=1) + [0.1, -0.2, 1.5], atol=1e-14)
    np.testing.assert_allclose(ref[:, 3:6], feats[:, :, 3:6].mean(axis=1), atol=1e-14)
    assert np.all(ref[:, 8] == 0.3) and np.all(ref[:, [6, 7, 9, 10, 11, 12, 13, 14, 15, 16, 17]] == 0.0)
    np.testing.assert_allclose(gen.initial_position(feats[0, :, 0:3]), feats[0, :, 0:3].mean(axis=0) + gen.offset)
    assert gen.reference_type is ReferenceType.FOLLOW_CENTROID


def test_follow_centroid_in_a_file_and_its_errors():
    sc = two_markers_apart()
    assert sc.reference.type is ReferenceType.FOLLOW_CENTROID
    np.testing.assert_allclose(sc.initial_body_state()[0:3], [0.0, 0.0, 1.0])  # above the centroid
    base = {
        "name": "x",
        "platform": "quad_x",
        "duration_s": 1.0,
        "control_rate_hz": 200,
        "features": [{"motion": "static", "position": [0, 0, 0]}, {"motion": "static", "position": [0.4, 0, 0]}],
    }
    ok = Scenario.from_dict({**base, "reference": {"type": "follow_centroid", "offset": [0, 0, 1.5], "yaw_deg": 90}})
    assert ok.reference.generator.yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(ok.initial_body_state()[0:3], [0.2, 0.0, 1.5])
    bad = {
        "reference.offset": {"type": "follow_centroid"},
        "reference.feature": {"type": "follow_centroid", "offset": [0, 0, 1], "feature": 1},
    }
    for key, ref in bad.items():
        with pytest.raises(ScenarioError) as err:
            Scenario.from_dict({**base, "reference": ref}, source="mine.yaml")
        assert f"mine.yaml: key '{key}'" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ScenarioError, match=r"key 'reference.feature': must be an integer in \[0, 1\]"):
        Scenario.from_dict({**base, "reference": {"type": "follow_feature", "offset": [0, 0, 1], "feature": 2}})
    with pytest.raises(ScenarioError, match="follow_centroid"):
        Scenario.from_dict({**base, "reference": {"type": "nope"}})


# --------------------------------------------------------------------- closed loop, P = 2 and P = 4
@pytest.mark.parametrize("P", [2, 4])
def test_every_feature_stays_in_view_recomputed_from_pose_and_true_feature(runs, P):
    res = runs[P]
    log, cos_alpha = res.log, res.scenario.platform.sensor.cos_fov
    assert res.summary["status"] == "completed" and res.scenario.n_features == P
    cb = _true_c_beta(res)
    np.testing.assert_allclose(cb, _cols(log, [f"cb{j + 1}" for j in range(P)]), atol=1e-8)
    after = log["t"] >= SETTLE_S
    assert cb[after].min(axis=0) == pytest.approx(np.array(res.summary["min_c_beta_after_settle_per_feature"]))
    assert np.all(cb[after].min(axis=0) >= cos_alpha - 0.02)
    if P == 2:  # the markers 2 m apart force the climb: the constraint is at work
        assert cb[after].min() <= cos_alpha + 0.04
        assert log["pz"].max() >= 1.0 / math.tan(math.radians(40.0)) + 0.05 - 0.02


@pytest.mark.parametrize("P", [2, 4])
def test_the_summary_per_feature_figures_are_those_of_the_log(runs, P):
    res = runs[P]
    log, s, cos_alpha = res.log, res.summary, res.scenario.platform.sensor.cos_fov
    cb = _cols(log, [f"cb{j + 1}" for j in range(P)])
    dt = res.scenario.control_period_s
    after = log["t"] >= SETTLE_S
    assert s["min_c_beta_per_feature"] == pytest.approx(list(cb.min(axis=0)), abs=1e-12)
    assert s["min_c_beta"] == pytest.approx(cb.min(), abs=1e-12)
    outside = cb < cos_alpha
    assert s["time_out_of_view_per_feature_s"] == pytest.approx(list(outside.sum(axis=0) * dt), abs=1e-9)
    assert s["time_out_of_view_after_settle_per_feature_s"] == pytest.approx(
        list((outside & after[:, None]).sum(axis=0) * dt), abs=1e-9
    )
    assert s["time_out_of_view_s"] == pytest.approx(outside.any(axis=1).sum() * dt, abs=1e-9)
    # and the file on disk says the same
    on_disk = json.loads((res.out_dir / "summary.json").read_text())
    for key in ("min_c_beta_per_feature", "time_out_of_view_per_feature_s", "time_out_of_view_s"):
        assert on_disk[key] == pytest.approx(s[key], abs=1e-12)
    assert on_disk["reference_type"] == "follow_centroid"


@pytest.mark.parametrize("P", [2, 4])
def test_the_reference_is_the_predicted_centroid_plus_offset(runs, P):
    res = runs[P]
    log, offset = res.log, np.asarray(res.scenario.reference.generator.offset)
    est = np.stack([_cols(log, [f"est{j + 1}_{a}" for a in "xyz"]) for j in range(P)], axis=1)
    est_v = np.stack([_cols(log, [f"est{j + 1}_v{a}" for a in "xyz"]) for j in range(P)], axis=1)
    true = np.stack([_cols(log, [f"feat{j + 1}_{a}" for a in "xyz"]) for j in range(P)], axis=1)
    ref = _cols(log, ["ref_px", "ref_py", "ref_pz"])
    # node 0 of the reference is the centroid of the *predicted* features (node 0) plus the offset
    np.testing.assert_allclose(ref, est.mean(axis=1) + offset, atol=1e-12)
    np.testing.assert_allclose(_cols(log, ["ref_vx", "ref_vy", "ref_vz"]), est_v.mean(axis=1), atol=1e-12)
    # ... which is the true centroid up to the predictor's error
    centroid_err = np.linalg.norm(ref - true.mean(axis=1) - offset, axis=1)
    predictor_err = np.linalg.norm(est - true, axis=2)
    assert np.all(centroid_err <= predictor_err.max(axis=1) + 1e-12)
    after = log["t"] >= SETTLE_S
    assert np.percentile(centroid_err[after], 95) <= 0.03 and centroid_err[after].max() <= 0.08
    assert res.summary["tracking_rms_3d_true_m"] == pytest.approx(
        np.sqrt(np.mean(np.sum((_cols(log, ["px", "py", "pz"]) - true.mean(axis=1) - offset) ** 2, axis=1)))
    )


@pytest.mark.parametrize("P", [2, 4])
def test_commanded_torques_stay_inside_the_motor_range(runs, P):
    res = runs[P]
    platform = res.scenario.platform
    t_lo, t_hi = platform.torque_bounds
    cmd = _cols(res.log, [f"tau_cmd{i + 1}" for i in range(platform.n_rotors)])
    assert np.all(np.isfinite(cmd))
    assert np.all(cmd >= t_lo - 1e-12) and np.all(cmd <= t_hi + 1e-12)
    assert res.summary["torque_command_outside_steps"] == 0
    # A rare QP failure (1-2 steps of 600-700 here) falls back to the shifted plan; the next step solves
    # again (a success, or a QP that stopped at its iteration limit, which is reported as such).
    status = res.log["status"]
    assert res.summary["fallback_steps"] <= 0.01 * len(status)
    fallback = np.char.startswith(status.astype(str), "fallback")
    assert not np.any(fallback[:-1] & fallback[1:])


@pytest.mark.parametrize("P", [2, 4])
def test_log_csv_has_every_feature_column_in_the_conventions_order(runs, P):
    res = runs[P]
    header = (res.out_dir / "log.csv").read_text().splitlines()[0].split(",")
    core = (
        ["t", *BODY]
        + [f"f{i}" for i in range(1, 5)]
        + [f"u{i}" for i in range(1, 5)]
        + [f"tau{i}" for i in range(1, 5)]
        + [f"cb{j}" for j in range(1, P + 1)]
        + ["ref_px", "ref_py", "ref_pz"]
        + [f"feat{j}_{a}" for j in range(1, P + 1) for a in "xyz"]
        + ["solve_ms", "status"]
    )
    assert header[: len(core)] == core
    assert header == list(LogColumns(4, P).names)
    log = read_log(res.out_dir / "log.csv")
    for j in range(1, P + 1):
        np.testing.assert_allclose(log[f"cb{j}"], res.log[f"cb{j}"], atol=1e-9)
        assert {f"est{j}_x", f"featv{j}_z", f"meas_age{j}"} <= set(log)


def test_the_plots_show_every_feature_and_compare_reads_both_runs(runs, capsys):
    for P, res in runs.items():
        assert {p.name for p in res.plots} == {"tracking.png", "timing.png"}
        assert all(p.stat().st_size > 20_000 for p in res.plots)
        fig = _figure(6.0, 4.0)
        ax_c, ax_t = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
        _c_beta(ax_c, res.log, res.scenario.platform.sensor.cos_fov)
        _feature_tracks(ax_t, res.log)
        labels_c = [t.get_text() for t in ax_c.get_legend().get_texts()]
        labels_t = [t.get_text() for t in ax_t.get_legend().get_texts()]
        assert [f"c_beta {j}" for j in range(1, P + 1)] == labels_c[:P]
        assert [f"feature {j}" for j in range(1, P + 1)] == labels_t[:P]
        np.testing.assert_allclose(ax_t.get_lines()[0].get_xdata(), res.log["feat1_x"])
    out = runs[4].out_dir / "compare.png"
    code = main(["compare", str(runs[2].out_dir), str(runs[4].out_dir), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0 and out.stat().st_size > 20_000
    assert "two-apart" in text and "square" in text


# --------------------------------------------------------------------- the built-in three-markers
def test_three_markers_keeps_all_three_in_view_and_climbs(three_markers):
    res = three_markers["perception"]
    log, cos_alpha = res.log, res.scenario.platform.sensor.cos_fov
    assert res.summary["status"] == "completed" and res.scenario.n_features == 3
    cb = _true_c_beta(res)
    np.testing.assert_allclose(cb, _cols(log, ["cb1", "cb2", "cb3"]), atol=1e-8)
    after = log["t"] >= SETTLE_S
    assert np.all(cb[after].min(axis=0) >= cos_alpha - 0.02)
    assert cb[after].min() <= cos_alpha + 0.02  # at the border: the spread is as wide as the view allows
    # at the full spread (1.6 m around (0.5, 0, 0)) the camera must be 1.6 / tan(40 deg) above the markers
    assert log["pz"].max() >= 1.6 / math.tan(math.radians(40.0)) + 0.05 - 0.03
    assert res.summary["torque_command_outside_steps"] == 0


def test_three_markers_without_perception_loses_them(three_markers):
    res = three_markers["ablation"]
    s, cos_alpha = res.summary, res.scenario.platform.sensor.cos_fov
    assert s["status"] == "completed" and s["perception"] is False
    assert min(s["min_c_beta_per_feature"]) < cos_alpha - 0.05
    assert max(s["time_out_of_view_per_feature_s"]) >= 0.5 and s["time_out_of_view_s"] >= 0.5
    assert res.log["pz"].max() <= 1.6  # it stays near the 1.5 m reference
