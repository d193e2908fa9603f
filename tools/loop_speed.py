"""Time the closed loop and compare its log against a saved one, bit for bit.

    tools/loop_speed.py record OUT.npz [--engine builtin|mujoco] [--duration S]
    tools/loop_speed.py compare REF.npz [--engine ...] [--duration S]
    tools/loop_speed.py time [--engine ...] [--duration S] [--repeat R]
    tools/loop_speed.py profile [--engine ...] [--duration S]
    tools/loop_speed.py against COMMIT [--duration S] [--repeat PAIRS]

``record``/``compare`` run ``increasing-speed`` (pinhole camera, no plots, no
progress bar) and save / check every ``log.csv`` column except the wall-clock
timing columns (``solve_ms``, ``feedback_ms``, ``step_ms``), which differ run
to run.  ``compare`` exits 1 on any difference (NaNs compare equal).
``time`` prints wall and process time per simulated second (median of R).
``against`` alternates this tree's built-in loop with COMMIT's (checked out in a
temporary git worktree), one fresh process per run and the order swapped every
pair, and prints both codes' seconds per simulated second and this code's
speed-up at the median: a ratio measured in the same minutes, which the VM's
drift affects far less than either absolute figure.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pnmpc.sim import Scenario, simulate
from pnmpc.sim.parts import PlantEngine

TIMING = {"solve_ms", "feedback_ms", "step_ms"}
ROOT = Path(__file__).resolve().parent.parent
# One run in a fresh process: the API that the code of 88fc8ac (issue #14's goal) already had.
_ONE_RUN = """
import sys, time
from pnmpc.sim import Scenario, simulate
sc = Scenario.load("increasing-speed").with_overrides(duration=float(sys.argv[1]))
simulate(sc.with_overrides(duration=0.3), progress=False, plots=False)
t0 = time.perf_counter()
simulate(sc, progress=False, plots=False)
print((time.perf_counter() - t0) / float(sys.argv[1]))
"""


def _one_run(src: Path, duration: float) -> float:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run(
        [sys.executable, "-c", _ONE_RUN, str(duration)], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.split()[-1])


def against(commit: str, duration: float, pairs: int) -> int:
    """Alternate this tree's loop with ``commit``'s; print both and the speed-up."""
    with tempfile.TemporaryDirectory(prefix="pnmpc-against-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), commit], check=True)
        try:
            theirs, ours = [], []
            for i in range(pairs):
                order = [("theirs", tree / "src"), ("ours", ROOT / "src")]
                for name, src in order if i % 2 == 0 else order[::-1]:
                    (theirs if name == "theirs" else ours).append(_one_run(src, duration))
                print(f"pair {i + 1}: {commit} {theirs[-1]:.4f}, this tree {ours[-1]:.4f} s/sim-s", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    ratios = [t / o for t, o in zip(theirs, ours)]
    print(
        f"{commit}: {min(theirs):.4f}-{max(theirs):.4f} s/sim-s ({1 / max(theirs):.1f}-{1 / min(theirs):.1f}x real time); "
        f"this tree: {min(ours):.4f}-{max(ours):.4f} ({1 / max(ours):.1f}-{1 / min(ours):.1f}x); "
        f"speed-up {statistics.median(ratios):.2f}x at the median ({min(ratios):.2f}-{max(ratios):.2f}), {pairs} pairs"
    )
    return 0


def scenario(engine: str, duration: float) -> Scenario:
    sc = Scenario.load("increasing-speed").with_overrides(duration=duration)
    return replace(sc, plant=replace(sc.plant, engine=PlantEngine(engine)))


def run(sc: Scenario):
    return simulate(sc, progress=False, plots=False)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["record", "compare", "time", "profile", "against"])
    ap.add_argument("file", nargs="?", help="the .npz of record/compare, the commit of against")
    ap.add_argument("--engine", default="builtin")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    if a.what == "against":
        return against(a.file, a.duration, a.repeat)
    sc = scenario(a.engine, a.duration)
    if a.what in ("record", "compare"):
        log = run(sc).log
        arrays = {k: np.asarray(v) for k, v in log.items() if k not in TIMING}
        if a.what == "record":
            np.savez(a.file, **arrays)
            print(f"recorded {len(arrays)} columns x {len(arrays['t'])} rows to {a.file}")
            return 0
        ref = np.load(a.file)
        bad = sorted(set(ref.files) ^ set(arrays))
        for k in ref.files:
            if k in arrays:
                x, y = ref[k], arrays[k]
                same = x.shape == y.shape and (
                    np.array_equal(x, y) if x.dtype.kind in "US" else np.array_equal(x, y, equal_nan=True)
                )
                if not same:
                    bad.append(k)
        print(f"{len(ref.files)} columns x {len(ref['t'])} rows: " + (f"DIFFER in {bad}" if bad else "bit-identical"))
        return 1 if bad else 0
    run(scenario(a.engine, 0.2))  # warm up: solver build / load
    if a.what == "profile":
        prof = cProfile.Profile()
        prof.enable()
        run(sc)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        pstats.Stats(prof).sort_stats("cumulative").print_stats(45)
        return 0
    walls, cpus, steps = [], [], []
    for _ in range(a.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        res = run(sc)
        walls.append((time.perf_counter() - w0) / a.duration)
        cpus.append((time.process_time() - c0) / a.duration)
        steps.append(float(np.sum(res.log["step_ms"])) / 1e3 / a.duration)  # wall time inside NMPC.step
    w, s = statistics.median(walls), statistics.median(steps)
    print(
        f"{a.engine}+pinhole: wall {w:.4f} s/sim-s (runs {[round(w, 4) for w in walls]}), "
        f"process {statistics.median(cpus):.4f} s/sim-s; NMPC.step {s:.4f} s/sim-s, "
        f"the rest {w - s:.4f} s/sim-s ({100 * (w - s) / w:.0f} %)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
