"""The rendered camera's per-frame log columns and their summary (no rendering needed)."""

from __future__ import annotations

import numpy as np
import pytest

from pnmpc import Platform
from pnmpc.perception.rendered import detection_columns
from pnmpc.sim.log import LogColumns
from pnmpc.sim.summary import summarize


def test_detection_rate_is_detected_frames_over_rendered_frames():
    """6 steps, frames on 4 of them, tag 1 seen in 3 and tag 2 in 2: rates 0.75, 0.5 and 5/8 overall."""
    quad = Platform.preset("quad_x")
    P = 2
    cols = LogColumns(quad.n_rotors, P, source=detection_columns(P))
    assert cols.names[-len(cols.source) :] == cols.source  # appended last
    assert cols.source[:2] == ("frame", "det1") and "det2_rot_err_deg" in cols.source
    K = 6
    log = {c: np.zeros(K) for c in cols.numeric}
    log["t"] = np.arange(K) * 0.005
    nan = np.nan
    log["frame"] = np.array([1, nan, 1, 1, nan, 1])
    log["det1"] = np.array([1, nan, 0, 1, nan, 1])
    log["det2"] = np.array([0, nan, 1, 0, nan, 1])
    log["det1_pos_err_m"] = np.array([0.001, nan, nan, 0.003, nan, 0.002])
    log["det2_pos_err_m"] = np.array([nan, nan, 0.004, nan, nan, 0.005])
    log["status"] = np.array(["success"] * K)
    log["fallback"] = np.array(["none"] * K)
    s = summarize(log, platform=quad, scenario_name="x", seed=0, perception=True, status="completed", wall_time_s=1.0)
    assert s["frames_rendered"] == 4
    assert s["detection_rate_per_feature"] == [0.75, 0.5]
    assert s["detection_rate"] == pytest.approx(5 / 8)
    assert s["detection_position_error_m"]["max"] == pytest.approx(0.005)
    assert s["detection_position_error_m"]["median"] == pytest.approx(0.003)


def test_no_detection_keys_without_the_rendered_camera():
    quad = Platform.preset("quad_x")
    cols = LogColumns(quad.n_rotors, 1)
    assert "frame" not in cols.names
