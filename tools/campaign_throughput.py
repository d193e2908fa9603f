#!/usr/bin/env python3
"""Campaign throughput with 1 and 2 local Dask workers, against the machine's own ceiling.

    .venv/bin/python tools/campaign_throughput.py [OUT_DIR] [--repeat R] [--duration S]

24 runs of ``increasing-speed`` (3 s each unless ``--duration``) on one solver.  Each repeat measures, one after the other:

* the campaign with 1 and with 2 local Dask workers: runs per minute, from the first submission to
  the last result (starting the cluster is excluded), and the overhead per run outside
  ``simulate()`` (scheduling, result transfer);
* the *bare ceiling*: the same runs through the same ``execute_run``, in one process, then split
  over two processes running at once, with no Dask (both processes warm, plain pipes).  Its
  speed-up is what this machine's two cores give this work; no scheduler can beat it.

The campaign's speed-up divided by the bare one is the campaign layer's parallel efficiency, which
depends less on how well the machine's cores scale at that moment than either speed-up (not
nothing: the two are measured one after the other).  A measuring aid (docs/campaigns.md,
"Speed"), not part of the library.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import shutil
import statistics
import tempfile
import time

from pnmpc.campaign import parse_campaign, read_table, run_campaign
from pnmpc.campaign.worker import execute_run, warm_solver

TEXT = (
    "name: bench\nscenario: increasing-speed\nduration_s: {duration}\n"
    "grid: {{features.0.speed_end_mps: [1.0, 2.0]}}\nseeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n"
)


def _bare_worker(commands, results) -> None:
    """Run the lists of runs it is sent, each through ``execute_run``; None ends it."""
    warmed = False
    while (runs := commands.get()) is not None:
        if not warmed:
            warm_solver(runs[0])
            warmed = True
            results.put(0.0)
            continue
        t0 = time.perf_counter()
        for run in runs:
            execute_run(run, None)
        results.put(time.perf_counter() - t0)


class BareCeiling:
    """Two warm worker processes without Dask: the wall of the runs alone and split over both."""

    def __init__(self, runs) -> None:
        ctx = mp.get_context("spawn")
        self.runs = list(runs)
        self.commands = [ctx.Queue(), ctx.Queue()]
        self.results = [ctx.Queue(), ctx.Queue()]
        self.procs = [
            ctx.Process(target=_bare_worker, args=(c, r), daemon=True) for c, r in zip(self.commands, self.results)
        ]
        for p in self.procs:
            p.start()
        for c, r in zip(self.commands, self.results):
            c.put(self.runs[:1])  # warm: imports and the solver
            r.get()

    def measure(self) -> tuple[float, float]:
        """(wall with one process, wall with two at once), s."""
        self.commands[0].put(self.runs)
        alone = self.results[0].get()
        t0 = time.perf_counter()
        for i, c in enumerate(self.commands):
            c.put(self.runs[i::2])
        for r in self.results:
            r.get()
        return alone, time.perf_counter() - t0

    def close(self) -> None:
        for c in self.commands:
            c.put(None)
        for p in self.procs:
            p.join(timeout=30)


def campaign_rate(spec, out: str, workers: int) -> tuple[float, float]:
    """(runs per minute, overhead per run outside simulate() as a fraction of a run)."""
    shutil.rmtree(out, ignore_errors=True)
    o = run_campaign(spec, out, workers=workers, progress=False, echo=lambda m: None)
    rows = read_table(o.out_dir)
    sim = sum(r["simulate_wall_s"] for r in rows) / len(rows)
    over = o.wall_s * workers / len(rows) - sim
    return 60 * len(rows) / o.wall_s, over / sim


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", nargs="?", default=None, help="scratch folder (default: a new temporary one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    a = ap.parse_args()
    base = a.out or tempfile.mkdtemp(prefix="pnmpc-throughput-")
    spec = parse_campaign(TEXT.format(duration=a.duration))
    bare = BareCeiling(spec.runs)
    campaign_ups, bare_ups, efficiencies = [], [], []
    try:
        for rep in range(a.repeat):
            r1, o1 = campaign_rate(spec, os.path.join(base, "w1"), 1)
            r2, o2 = campaign_rate(spec, os.path.join(base, "w2"), 2)
            alone, together = bare.measure()
            up, ceiling = r2 / r1, alone / together
            campaign_ups.append(up)
            bare_ups.append(ceiling)
            efficiencies.append(up / ceiling)
            print(
                f"repeat {rep + 1}: campaign {r1:.1f} runs/min with 1 worker, {r2:.1f} with 2 "
                f"(speed-up {up:.2f}x; overhead {100 * o1:.1f} % / {100 * o2:.1f} % of a run); "
                f"bare ceiling {60 * len(spec.runs) / alone:.1f} -> {60 * len(spec.runs) / together:.1f} runs/min "
                f"(speed-up {ceiling:.2f}x); campaign / ceiling {up / ceiling:.2f}",
                flush=True,
            )
    finally:
        bare.close()

    def median_range(v):
        return f"{statistics.median(v):.2f} ({min(v):.2f}-{max(v):.2f})"

    print(
        f"medians of {a.repeat}: campaign speed-up {median_range(campaign_ups)}x, bare ceiling "
        f"{median_range(bare_ups)}x, campaign / ceiling {median_range(efficiencies)}; load {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":  # the local cluster and the bare workers spawn processes
    main()
