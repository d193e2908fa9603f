#!/usr/bin/env python3
"""Campaign throughput with 1 and 2 local Dask workers (docs/campaigns.md, "Speed").

24 runs of 3 s of ``increasing-speed`` on one solver; the run wall is from the first submission to
the last result (it excludes starting the cluster). Prints runs per minute, the speed-up, and the
overhead per run outside ``simulate()``. Run it on an idle machine::

    .venv/bin/python tools/campaign_throughput.py [OUT_DIR]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

from pnmpc.campaign import parse_campaign, read_table, run_campaign

TEXT = (
    "name: bench\nscenario: increasing-speed\nduration_s: 3.0\n"
    "grid: {features.0.speed_end_mps: [1.0, 2.0]}\nseeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n"
)

if __name__ == "__main__":  # the local cluster spawns processes
    base = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="pnmpc-throughput-")
    rate = {}
    for workers in (1, 2):
        out = os.path.join(base, f"w{workers}")
        shutil.rmtree(out, ignore_errors=True)
        o = run_campaign(parse_campaign(TEXT), out, workers=workers, progress=False)
        rows = read_table(o.out_dir)
        sim = sum(r["simulate_wall_s"] for r in rows) / len(rows)
        rate[workers] = 60 * len(rows) / o.wall_s
        over = o.wall_s * workers / len(rows) - sim
        print(
            f"{workers} worker(s): {rate[workers]:.1f} runs/min; simulate() mean {sim:.3f} s; "
            f"overhead outside simulate() {over:.4f} s per run ({100 * over / sim:.1f} %)"
        )
    print(f"speed-up with 2 workers: {rate[2] / rate[1]:.2f}x; load {os.getloadavg()[0]:.2f}")
