"""What a Dask worker runs: one campaign run, and the solver warm-up.

These functions are sent to the workers by reference (``pnmpc.campaign.worker.execute_run``),
so a worker needs pnmpc installed (with its acados and a C compiler if a
solver must be built there) and nothing else of the client.  They never
raise for a run's own failure: the returned record says what happened.
"""

from __future__ import annotations

import contextlib
import enum
import os
import signal
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from .._bounds import MIN_RUN_STEPS
from .._c_stdout import c_stdout_to
from .spec import Fault, RunSpec

__all__ = ["RunStatus", "execute_run", "first_loss", "problem_key", "warm_solver"]


class RunStatus(enum.Enum):
    """How a run ended: the ``status`` column's values (``docs/formats.md``).

    Records and the table hold the ``value`` (``"completed"``, ...).
    """

    COMPLETED = "completed"
    DIVERGED = "diverged"
    FAILED = "failed"


def _where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _inject(fault: Fault) -> None:
    """The test-only faults of ``test_faults``."""
    if fault is Fault.RAISE:
        raise RuntimeError("fault injected on purpose (test_faults: raise)")
    if fault is Fault.DIVERGE:
        from ..sim import SimulationDivergedError

        raise SimulationDivergedError("fault injected on purpose (test_faults: diverge)")
    if fault is Fault.EXIT:
        os._exit(3)
    if fault is Fault.SEGFAULT:
        os.kill(os.getpid(), signal.SIGSEGV)
        time.sleep(10.0)  # the signal is delivered asynchronously


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".replace("\n", " ")
    return text if len(text) <= 500 else text[:497] + "..."


def execute_run(run: RunSpec, out_dir: str | None, logs: bool = False, plots: bool = False) -> dict[str, Any]:
    """Run one campaign run; never raises for the run's own failure.

    Parameters
    ----------
    run : RunSpec
    out_dir : str or None
        The campaign folder; with ``logs`` or ``plots`` the run writes
        ``runs/<run_id>/log.csv`` (and its pages) there, on the worker's file
        system.
    logs, plots : bool

    Returns
    -------
    dict
        ``record`` (status, error, timings, worker) and ``summary`` (the
        run's ``summary.json`` content, or None when the run produced none).
    """
    from ..sim import (  # lazy: the client need not load acados
        SimulationDivergedError,
        simulate,
    )

    t0 = time.perf_counter()
    record: dict[str, Any] = {"run_id": run.run_id, "seed": run.seed, "worker": _where(), "error": ""}
    summary = None
    sim_wall = None
    try:
        scenario = run.scenario()
        folder = Path(out_dir) / "runs" / run.run_id if (out_dir and (logs or plots)) else None
        ts = time.perf_counter()
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
        try:
            if run.fault is not None:
                _inject(run.fault)
            with c_stdout_to(str(folder / "acados.log") if folder is not None else os.devnull):
                result = simulate(scenario, folder, seed=run.seed, progress=False, plots=plots)
            summary = result.summary
            record.update(first_loss(result.log, summary.get("cos_alpha")))
            record["status"] = RunStatus.COMPLETED.value
        except SimulationDivergedError as exc:
            sim_wall = time.perf_counter() - ts
            record["status"] = RunStatus.DIVERGED.value
            record["error"] = _error_text(exc)
            if folder is None and run.fault is None:
                # The loop writes a failed run's summary only next to a log: run it again (it is
                # deterministic) into a scratch folder, for its metrics up to the divergence.
                tr = time.perf_counter()
                with tempfile.TemporaryDirectory(prefix="pnmpc-diverged-") as scratch:
                    summary, log = _diverged_record(
                        simulate, SimulationDivergedError, scenario, Path(scratch), run.seed
                    )
                record["rerun_wall_s"] = time.perf_counter() - tr
            else:
                summary, log = _read_run(folder) if folder is not None else (None, None)
            if summary is not None and log is not None:
                record.update(first_loss(log, summary.get("cos_alpha")))
        if sim_wall is None:
            sim_wall = time.perf_counter() - ts
    except Exception as exc:  # noqa: BLE001 - a run's failure is data, not a campaign error
        record["status"] = RunStatus.FAILED.value
        tb = traceback.extract_tb(exc.__traceback__)
        at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        record["error"] = _error_text(exc) + at
    record["simulate_wall_s"] = sim_wall
    record["task_wall_s"] = time.perf_counter() - t0
    return {"record": record, "summary": summary}


def _read_run(folder: Path) -> tuple[dict | None, dict | None]:
    """``summary.json`` and ``log.csv`` of a run folder, each None if absent or unreadable."""
    import json

    from ..errors import LogFormatError
    from ..sim import read_log

    summary = log = None
    with contextlib.suppress(OSError, ValueError):
        summary = json.loads((folder / "summary.json").read_text())
    with contextlib.suppress(OSError, LogFormatError):
        log = read_log(folder / "log.csv")
    return (summary if isinstance(summary, dict) else None), log


def _diverged_record(simulate, diverged, scenario, scratch: Path, seed: int) -> tuple[dict | None, dict | None]:
    """Run a diverging scenario again with its log into ``scratch``; its summary and log."""
    with c_stdout_to(os.devnull):
        try:
            simulate(scenario, scratch, seed=seed, progress=False, plots=False)
        except diverged:
            pass
    return _read_run(scratch)


def first_loss(log: dict, cos_alpha: float | None) -> dict[str, float | None]:
    """When a feature first left the field of view, and how fast the marker had moved by then.

    Returns ``first_loss_t_s`` (s) and ``first_loss_marker_peak_speed_mps``:
    the highest speed of any feature from the start up to that step, m/s (a
    marker is often lost near a turn-around, where it is slow: the speed it
    had reached is the figure that answers "how fast before it is lost").
    Both None if no feature ever left the view.
    """
    import numpy as np

    P = len([c for c in log if c.startswith("cb") and c[2:].isdigit()])
    none: dict[str, float | None] = {"first_loss_t_s": None, "first_loss_marker_peak_speed_mps": None}
    if not P or cos_alpha is None or not len(log["t"]):
        return none
    cb = np.column_stack([log[f"cb{j + 1}"] for j in range(P)])
    out = np.flatnonzero((cb < cos_alpha).any(axis=1))
    if not out.size:
        return none
    k = int(out[0])
    speeds = [
        np.linalg.norm(np.column_stack([log[f"featv{j + 1}_{a}"][: k + 1] for a in "xyz"]), axis=1).max()
        for j in range(P)
        if f"featv{j + 1}_x" in log
    ]
    return {
        "first_loss_t_s": float(log["t"][k]),
        "first_loss_marker_peak_speed_mps": float(max(speeds)) if speeds else None,
    }


def problem_key(run: RunSpec) -> str:
    """What decides the run's solver, from the scenario mapping: platform, features and controller.

    Runs with one key share one generated solver; the campaign warms each
    key's solver once before fanning out.  The key is conservative (any
    controller key counts), so two keys may still share a solver: warming
    the second is then a cache hit.
    """
    from .identity import canonical_json

    data = run.scenario_data
    return canonical_json(
        [data.get("platform"), len(data.get("features") or ()), data.get("controller"), data.get("control_rate_hz")]
    )


def warm_solver(run: RunSpec) -> dict[str, Any]:
    """Build (or load) the solver of ``run``'s problem into the solver cache: the shortest run of it (two steps).

    Returns the wall time and the error (if any; the runs themselves report it).
    """
    from ..sim import simulate

    t0 = time.perf_counter()
    try:
        rate = float(run.scenario_data["control_rate_hz"])
        shortest = RunSpec(
            run.run_id,
            run.axes,
            run.seed,
            {**run.scenario_data, "duration_s": MIN_RUN_STEPS / rate},
            run.source,
            run.base_dir,
        )
        with c_stdout_to(os.devnull):
            simulate(shortest.scenario(), None, seed=run.seed, progress=False, plots=False)
        error = ""
    except Exception as exc:  # noqa: BLE001 - the runs themselves will report it
        error = _error_text(exc)
    return {"wall_s": time.perf_counter() - t0, "error": error, "worker": _where()}
