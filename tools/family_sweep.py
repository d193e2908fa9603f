#!/usr/bin/env python3
"""The built-in scenarios, with and without perception, on every platform of tests/platform_family.py.

One JSON line per run on stdout (docs/family-results.md was made from them):

    .venv/bin/python tools/family_sweep.py [SCENARIOS (comma-separated)] [DURATION_S] [PLATFORMS (comma-separated)]
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import platform_family
from pnmpc.sim import Scenario, simulate
from pnmpc.sim.simulate import SimulationDivergedError


def main() -> None:
    names = (
        sys.argv[1].split(",") if len(sys.argv) > 1 and sys.argv[1] else ["increasing-speed", "circle-hover", "flight"]
    )
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else None
    only = sys.argv[3].split(",") if len(sys.argv) > 3 else None
    for plat in platform_family.platform_family():
        if only and plat.name not in only:
            continue
        for name in names:
            for perception in (True, False):
                sc = Scenario.load(name).with_overrides(platform=plat, perception=perception, duration=duration)
                t0 = time.time()
                rec = {"platform": plat.name, "scenario": name, "perception": perception}
                try:
                    r = simulate(sc, progress=False, plots=False)
                    s = r.summary
                    tilt = np.degrees(np.arccos(np.clip(np.cos(r.log["roll"]) * np.cos(r.log["pitch"]), -1, 1)))
                    rec.update(
                        status=s["status"],
                        min_cb=s.get("min_c_beta_after_settle"),
                        out_s=s.get("time_out_of_view_after_settle_s"),
                        rms3d=s.get("tracking_rms_3d_m"),
                        rmsx=s.get("tracking_rms_x_m"),
                        tilt_max=float(tilt.max()),
                        outside=s.get("torque_command_outside_steps"),
                        fallback=s.get("fallback_steps"),
                        qp_iter_max=float(np.max(r.log["qp_iter"])),
                        qp_at_limit=int((s.get("fallback_reasons") or {}).get("qp_iteration_limit", 0)),
                    )
                except SimulationDivergedError as exc:
                    rec.update(status="diverged", error=str(exc))
                rec["wall_s"] = round(time.time() - t0, 1)
                print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
