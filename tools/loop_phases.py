"""Wall-clock time per phase of the closed loop (increasing-speed, no plots).

    tools/loop_phases.py [--engine builtin|mujoco] [--camera pinhole|rendered] [--duration S]

Wraps the loop's calls (plant step and state reads, camera poll, predictor
update, preview, reference, NMPC.step, log row) with perf_counter
accumulators (~0.3 us of overhead each) and prints us per control step; the
remainder is the loop's own code.  A measuring aid, not part of the library.
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections import defaultdict
from dataclasses import replace

from pnmpc.controller import NMPC
from pnmpc.perception import FeaturePredictor
from pnmpc.sim import Scenario
from pnmpc.sim.parts import CameraModel, PinholeSource, PlantEngine
from pnmpc.sim.plant import Plant

sim = importlib.import_module("pnmpc.sim.simulate")
acc: dict[str, float] = defaultdict(float)


def wrap(owner, name: str, label: str) -> None:
    inner = getattr(owner, name)

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            acc[label] += time.perf_counter() - t0

    setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--engine", default=None, help="builtin (default) or mujoco (the default with --camera rendered)")
    ap.add_argument("--camera", default="pinhole")
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    if a.camera == "rendered" and a.engine not in (None, "mujoco"):
        ap.error("--camera rendered needs --engine mujoco (the rendered camera exists only on the MuJoCo plant)")
    a.engine = a.engine or ("mujoco" if a.camera == "rendered" else "builtin")
    sc = Scenario.load("increasing-speed").with_overrides(duration=a.duration)
    sc = replace(
        sc,
        plant=replace(sc.plant, engine=PlantEngine(a.engine)),
        camera=replace(sc.camera, model=CameraModel(a.camera)),
    )
    sim.simulate(sc.with_overrides(duration=0.2), progress=False, plots=False)  # warm up
    plant_cls = Plant
    if a.engine == "mujoco":
        from pnmpc.sim.mujoco_plant import MujocoPlant as plant_cls
    wrap(plant_cls, "step", "plant.step")
    wrap(plant_cls, "measured_state", "plant state reads")
    wrap(plant_cls, "true_state", "plant state reads")
    wrap(PinholeSource, "poll", "camera poll")
    if a.camera == "rendered":
        from pnmpc.perception import apriltag
        from pnmpc.perception.rendered import RenderedSource

        wrap(RenderedSource, "poll", "camera poll")
        wrap(RenderedSource, "_draw", "  draw")
        wrap(RenderedSource, "_read", "  read back")
        wrap(apriltag.TagDetector, "find", "  cv2.aruco find")
        wrap(apriltag.TagDetector, "_subpix", "  cornerSubPix")
        wrap(apriltag, "refine_corners", "  edge fit")
        wrap(apriltag.TagDetector, "_pose", "  solvePnP")
    wrap(FeaturePredictor, "update", "predictor update")
    wrap(sim, "_preview", "preview")
    wrap(sim, "_true_features", "true features")
    wrap(type(sc.reference.generator), "__call__", "reference")
    wrap(NMPC, "step", "NMPC.step")
    wrap(importlib.import_module("pnmpc.sim._step_log").StepLog, "write", "log row")
    wrap(sim, "check_diverged", "divergence check")
    t0 = time.perf_counter()
    res = sim.simulate(sc, progress=False, plots=False)
    total = time.perf_counter() - t0
    K = len(res.log["t"])
    print(f"{a.engine}+{a.camera}, {a.duration:g} s, {K} steps: {total / a.duration:.4f} s per simulated second")
    for label, v in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"  {label:18s} {1e6 * v / K:7.1f} us/step  {v / a.duration:.4f} s/sim-s  {100 * v / total:5.1f} %")
    rest = total - sum(v for label, v in acc.items() if not label.startswith(" "))  # indented: inside another
    print(
        f"  {'rest (loop, setup)':18s} {1e6 * rest / K:7.1f} us/step  {rest / a.duration:.4f} s/sim-s  "
        f"{100 * rest / total:5.1f} %"
    )


if __name__ == "__main__":
    main()
