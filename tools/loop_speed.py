"""Time the closed loop and compare its log against a saved one, bit for bit.

    tools/loop_speed.py record OUT.npz [--engine builtin|mujoco] [--duration S]
    tools/loop_speed.py compare REF.npz [--engine ...] [--duration S]
    tools/loop_speed.py time [--engine ...] [--duration S] [--repeat R]
    tools/loop_speed.py profile [--engine ...] [--duration S]

``record``/``compare`` run ``increasing-speed`` (pinhole camera, no plots, no
progress bar) and save / check every ``log.csv`` column except the wall-clock
timing columns (``solve_ms``, ``feedback_ms``, ``step_ms``), which differ run
to run.  ``compare`` exits 1 on any difference (NaNs compare equal).
``time`` prints wall and process time per simulated second (median of R).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time
from dataclasses import replace

import numpy as np

from pnmpc.sim import Scenario, simulate
from pnmpc.sim.parts import PlantEngine

TIMING = {"solve_ms", "feedback_ms", "step_ms"}


def scenario(engine: str, duration: float) -> Scenario:
    sc = Scenario.load("increasing-speed").with_overrides(duration=duration)
    return replace(sc, plant=replace(sc.plant, engine=PlantEngine(engine)))


def run(sc: Scenario):
    return simulate(sc, progress=False, plots=False)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["record", "compare", "time", "profile"])
    ap.add_argument("file", nargs="?")
    ap.add_argument("--engine", default="builtin")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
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
