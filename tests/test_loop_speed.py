"""The shortcuts of the fast closed loop give exactly what the plain code gives.

(The whole-loop check is ``tools/loop_speed.py record/compare``, and
``tests/test_golden_steps.py`` for the short closed loops.)
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pnmpc.errors import PredictorConfigError
from pnmpc.perception import FeaturePredictor, MotionModel
from pnmpc.perception.predictor import _positive_definite_3x3
from pnmpc.sim._buffered import BufferedFunction
from pnmpc.sim.motions import BackAndForthMotion, CircleMotion, FigureEightMotion, StaticMotion


def test_buffered_function_matches_the_plain_call():
    x, m = ca.SX.sym("x", 3), ca.SX.sym("m", 3, 4)
    f = ca.Function("f", [x, m], [ca.sin(x) * ca.sum2(m), ca.mtimes(m.T, x)])
    rng = np.random.default_rng(1)
    xv, mv = rng.standard_normal(3), rng.standard_normal((3, 4))
    fb = BufferedFunction(f)
    fb.inputs[0][:] = xv
    fb.inputs[1][:] = mv.T  # (4, 3) C order = the (3, 4) argument in column-major order
    fb()
    ref = [np.asarray(r).ravel() for r in f(xv, mv)]
    for got, want in zip(fb.outputs, ref):
        assert np.array_equal(got, want)  # bit for bit


@pytest.mark.parametrize(
    "motion",
    [
        BackAndForthMotion(start=(0, 0, 0), end=(2, 0.3, 0.1), speed_start_mps=0.3, speed_end_mps=3.0, ramp_time_s=7.0),
        CircleMotion(center=(1, 2, 0), radius=1.3, speed_mps=1.7, phase0=0.3),
        FigureEightMotion(center=(0.1, 0.2, 0), size=1.2, period_s=7.3),
        StaticMotion(position=(1, 2, 3)),
    ],
)
def test_motion_vectorised_over_the_control_grid_is_bit_identical(motion):
    # simulate() evaluates the true features over blocks of control steps at once.
    period = 1 / 200
    times = np.arange(3000) * period
    one_by_one = np.array([motion.state(k * period) for k in range(times.size)])
    assert np.array_equal(motion.state(times), one_by_one)


@pytest.mark.parametrize("model", list(MotionModel))
def test_predict_is_bit_identical_to_the_plain_formula(model):
    # predict() folds the kinematic formula into fewer numpy calls; every number must stay the same.
    rng = np.random.default_rng(3)
    pred = FeaturePredictor(model, 50.0)
    pred.initialize(0.0, rng.standard_normal(3), 0.01 * np.eye(3), velocity=rng.standard_normal(3))
    for k in range(1, 40):
        pred.update(k / 60, rng.standard_normal(3) * 3, 1e-3 * np.eye(3))
        x, t0 = pred.state, pred.time
        nodes = t0 + rng.uniform(-0.01, 0.02) + 0.025 * np.arange(21)
        dt = (nodes - t0)[:, None]
        p, v = x[0:3], x[3:6]
        if model is MotionModel.CONSTANT_ACCELERATION:
            a = x[6:9]
            plain = np.hstack([p + dt * v + 0.5 * dt**2 * a, v + dt * a])
        else:
            plain = np.hstack([p + dt * v, np.broadcast_to(v, (21, 3))])
        strided = np.empty((21, 3, 6))[:, 1, :]  # a feature's slice of the loop's (N+1, P, 6) array
        assert np.array_equal(pred.predict(nodes, out=strided), plain)
        assert np.array_equal(pred.predict(nodes), plain)


def test_covariance_check_accepts_and_rejects_as_the_eigenvalue_test():
    rng = np.random.default_rng(0)
    for _ in range(3000):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        ev = 10.0 ** rng.uniform(-12, 2, 3) * rng.choice([1, 1, -1], 3)
        a = q @ np.diag(ev) @ q.T
        a = 0.5 * (a + a.T)
        psd = np.min(np.linalg.eigvalsh(a)) >= -1e-12 * max(1.0, float(np.max(np.abs(a))))
        assert psd or not _positive_definite_3x3(a)  # the shortcut never passes a matrix the test rejects
    pred = FeaturePredictor(MotionModel.CONSTANT_VELOCITY, 1.0)
    # eigenvalues 1, 1e-9, -1e-9: the determinant is within rounding of zero, the matrix is not PSD
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    with pytest.raises(PredictorConfigError, match="semi-definite"):
        pred.update(0.0, np.zeros(3), q @ np.diag([1.0, 1e-9, -1e-9]) @ q.T)
    assert pred.update(0.0, np.zeros(3), np.diag([1e-4, 1e-4, 0.0]))  # singular but PSD: accepted


def test_the_alternation_tool_measures_two_trees_and_removes_its_worktree():
    """``tools/loop_speed.py against HEAD``: both trees are the same code, so both run; the worktree goes."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        pytest.skip("needs a git checkout")
    before = subprocess.run(["git", "-C", str(root), "worktree", "list"], capture_output=True, text=True).stdout
    out = subprocess.run(
        [
            sys.executable,
            str(root / "tools" / "loop_speed.py"),
            "against",
            "HEAD",
            "--duration",
            "0.3",
            "--repeat",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert [line.split(":")[0] for line in lines[-3:-1]] == ["pair 1", "pair 2"]
    assert "speed-up" in lines[-1] and "2 pairs" in lines[-1]
    after = subprocess.run(["git", "-C", str(root), "worktree", "list"], capture_output=True, text=True).stdout
    assert after == before  # the temporary worktree is gone
