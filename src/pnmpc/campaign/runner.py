"""Running a campaign on Dask: a local cluster, or an existing one.

:func:`run_campaign` submits every run that has no record yet, one task per
run, and writes each result as it arrives (:mod:`pnmpc.campaign.table`), so
an interrupted campaign keeps every finished run and ``--resume`` runs only
the rest.

Faults: a run that raises or diverges comes back as a record (the worker
function catches it).  A run whose worker process dies (a segfault, the
nanny's memory limit) is tried twice in all: a second death records it as a
final ``failed`` that ``--resume`` does not run again.  The scheduler itself
tries a task ``allowed-failures + 1`` times before it reports the death
(``KilledWorker``); the campaign counts those tries, and resubmits only while
fewer than two deaths are counted, so a run is tried ``max(2,
allowed-failures + 1)`` times.  The local cluster's scheduler is configured
so that a death is reported at once (``allowed-failures: 0``, the retry is
ours) and each single-threaded worker holds one task at a time
(``worker-saturation: 1.0``: a dying worker takes no queued bystander down
with it); an external scheduler should be started with the same two settings
(``docs/campaigns.md``).  A run lost for another reason (the cluster went
away, the campaign was interrupted, the task was cancelled on the cluster) is
recorded ``failed`` with that reason and run again by ``--resume``.

Workers must be single-threaded: a run redirects its process's C stdout
(acados's messages) into its own file.  A cluster with a multi-threaded
worker is refused.
"""

from __future__ import annotations

import contextlib
import json
import operator
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import CampaignError, short_repr
from .spec import CampaignSpec, RunSpec
from .table import CAMPAIGN_MARK, is_finished, write_json_atomically, write_record, write_table
from .worker import RunStatus, execute_run, problem_key, warm_solver

__all__ = ["CampaignOutcome", "local_client", "require_dask", "run_campaign"]

#: Worker deaths after which a run is recorded as a final failure (not run again by ``--resume``).
LOST_WORKER_DEATHS = 2

#: Dask's periodic work slowed down on the local cluster, where it competes with the runs for the
#: same cores (docs/campaigns.md, "Speed", measures what it took and what these leave).  The
#: price: the dashboard's system and memory plots refresh every 2 s and 1 s, a blocked event
#: loop is noticed after 200 ms, and the dashboard's "Profile" page stays empty.  A key to which the
#: user's Dask configuration (a file or a DASK_* variable) gives another value keeps that value.
QUIET_LOCAL_CLUSTER = {
    "distributed.admin.tick.interval": "200ms",  # the event-loop watchdog (default 20 ms)
    "distributed.worker.profile.enabled": False,  # the statistical profiler, 100 samples a second
    "distributed.worker.memory.monitor-interval": "1s",  # the nannies' memory polls (default 100 ms)
    "distributed.admin.system-monitor.interval": "2s",  # CPU, memory and network samples (default 500 ms)
}


def require_dask():
    """Import ``dask.distributed``, or say which extra installs it."""
    try:
        import distributed
        import pyarrow  # noqa: F401
    except ImportError as exc:
        raise CampaignError(
            f"campaigns need dask[distributed] and pyarrow ({exc.name} is missing): pip install 'pnmpc[campaign]'"
        ) from None
    return distributed


@dataclass
class CampaignOutcome:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    out_dir : Path
    total : int
        Runs of the campaign.
    skipped : int
        Runs that had a record already (``--resume``).
    executed : list of str
        Run ids run this time.
    rows : list of dict
        The table.
    wall_s : float
        Wall time from the first submission to the last result, s (0 when nothing ran).
    warm_s : float
        Wall time of building or loading each problem's solver on the workers before the runs, s.
    dashboard : str or None
    """

    out_dir: Path
    total: int
    skipped: int
    executed: list[str] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    warm_s: float = 0.0
    dashboard: str | None = None

    def counts(self) -> dict[str, int]:
        out = {s.value: 0 for s in RunStatus}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out


def _prepare_out(spec: CampaignSpec, out_dir: Path, resume: bool) -> None:
    mark = out_dir / CAMPAIGN_MARK
    if mark.exists() and not resume:
        raise CampaignError(f"{out_dir}: holds a campaign already; pass --resume to continue it, or another --out")
    if mark.exists():
        held = _held_campaign_name(mark)
        if held != spec.name:  # a changed file of the same campaign resumes; another campaign must not mix in
            what = f"campaign {short_repr(held)}" if held is not None else f"a {CAMPAIGN_MARK} that cannot be read"
            raise CampaignError(
                f"{out_dir}: holds {what}, not {short_repr(spec.name)}; --resume continues the same campaign, "
                "so give this one another --out"
            )
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignError(f"{out_dir}: exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    from .. import __version__

    # atomic: an interrupt while it is written must not leave a mark that a --resume cannot read
    write_json_atomically(
        mark,
        {
            "name": spec.name,
            "source": spec.source,
            "scenario": spec.scenario_source,
            "axes": list(spec.axis_keys),
            "runs": len(spec.runs),
            "pnmpc": __version__,
        },
    )


def _held_campaign_name(mark: Path) -> str | None:
    """The ``name`` in an output folder's campaign.json, or None if it cannot be read."""
    try:
        name = json.loads(mark.read_text(encoding="utf-8")).get("name")
    except (OSError, ValueError, AttributeError):
        return None
    return name if isinstance(name, str) else None


@contextlib.contextmanager
def local_client(workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` of a new local cluster, configured for campaigns; closed on exit.

    ``workers`` single-threaded worker processes (default: one per core),
    each under a nanny that restarts it if its run kills it.

    Parameters
    ----------
    workers : int, optional
        Number of worker processes, >= 0; None (or 0) for ``os.cpu_count()``.

    Raises
    ------
    CampaignError
        If ``workers`` is not an integer >= 0.
    """
    with _client(None, workers) as client:
        yield client


def _checked_workers(workers) -> int | None:
    """``workers`` as an int (any integer type), or None; a CampaignError for anything else or a negative count."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not hasattr(workers, "__index__") or operator.index(workers) < 0:
        shown = workers if isinstance(workers, (bool, int)) else type(workers).__name__
        raise CampaignError(f"workers must be an integer >= 0 (0 or None: one per core), got {shown}")
    return operator.index(workers)


def _checked_scheduler(address: str) -> None:
    """A CampaignError unless ``address`` is a Dask address: a known scheme, and host and port where it has them."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address)  # no scheme: tcp
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r}; known: {', '.join(sorted(backends))}")
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise CampaignError(
            f"--scheduler {short_repr(address)}: not a scheduler address like tcp://host:8786 ({str(exc)[:120]})"
        ) from None


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int | None, runs: int | None = None) -> Iterator[Any]:
    distributed = require_dask()
    import dask

    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # no more workers than runs to do: each idle one would only start a process and import pnmpc
    n = _checked_workers(workers) or os.cpu_count() or 1
    n = n if runs is None else min(n, max(1, runs))
    import logging

    # A worker killed by its run is the campaign's data (the run's record says so), not a scheduler error.
    quiet = logging.getLogger("distributed.scheduler")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    with contextlib.ExitStack() as stack:
        stack.callback(quiet.setLevel, level)
        stack.enter_context(
            dask.config.set(
                {
                    "distributed.scheduler.allowed-failures": 0,
                    "distributed.scheduler.worker-saturation": 1.0,
                    **_unless_user_set(QUIET_LOCAL_CLUSTER),
                }
            )
        )
        cluster = stack.enter_context(
            distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR)
        )
        client = distributed.Client(cluster)
        from ._plugin import IgnoreInterrupt

        client.register_plugin(IgnoreInterrupt())
        try:
            yield client
        finally:
            client.close()


def _shipped_default(key: str) -> Any:
    """The value Dask's packages ship for the dotted ``key`` (their own YAML files), or None."""
    import dask
    import distributed  # noqa: F401 - registers distributed's shipped defaults

    value = None
    for defaults in dask.config.defaults:  # later ones override
        node: Any = defaults
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        value = node if node is not None else value
    return value


def _unless_user_set(settings: dict[str, Any]) -> dict[str, Any]:
    """The ``settings`` whose key still has the value Dask ships (a user's other value wins)."""
    import dask

    return {k: v for k, v in settings.items() if dask.config.get(k, None) == _shipped_default(k)}


def check_single_threaded(client, where: str) -> None:
    """Refuse a cluster with a worker of more than one thread.

    Raises
    ------
    CampaignError
        Naming the worker and how to start single-threaded ones.
    """
    workers = client.scheduler_info(n_workers=-1).get("workers", {})
    multi = sorted((addr, w.get("nthreads", 1)) for addr, w in workers.items() if w.get("nthreads", 1) > 1)
    if multi:
        addr, n = multi[0]
        raise CampaignError(
            f"{where}: worker {addr} has {n} threads ({len(multi)} multi-threaded worker(s)); campaign runs need "
            f"single-threaded workers: start them with `dask worker ADDRESS --nthreads 1 --nworkers auto`"
        )


def _scheduler_allowed_failures(client) -> int | None:
    """The scheduler's ``allowed-failures``, or None if it does not say."""
    with contextlib.suppress(Exception):  # a scheduler that refuses run_on_scheduler
        return int(client.run_on_scheduler(_allowed_failures))
    return None


def _allowed_failures(dask_scheduler) -> int:
    return dask_scheduler.allowed_failures


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    warm: bool = True,
    on_result: Callable[[RunSpec, dict], None] | None = None,
    echo: Callable[[str], None] | None = None,
    client: Any = None,
) -> CampaignOutcome:
    """Run the campaign's missing runs on Dask and write the table.

    Parameters
    ----------
    spec : CampaignSpec
    out_dir : str or Path
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); then
        ``workers`` is ignored.
    resume : bool
        Continue the campaign in ``out_dir``: skip every run with a record.
    progress : bool
        A tqdm bar over finished runs, on stderr.
    warm : bool
        Build each distinct solver once, in parallel, before the runs.
    on_result : callable, optional
        ``on_result(run, record)`` after each run's record is written (a
        KeyboardInterrupt raised there stops the campaign like Ctrl-C).
    echo : callable, optional
        Where the dashboard address and messages go (default stderr).
    client : distributed.Client, optional
        Use this client (e.g. of :func:`local_client`) instead of starting a
        cluster; ``workers`` and ``scheduler`` are then ignored.

    Returns
    -------
    CampaignOutcome

    Raises
    ------
    CampaignError
        A folder that holds a campaign without ``resume``, an unreachable
        scheduler, a missing extra, a ``workers`` that is not an integer >= 0
        when the campaign starts its own cluster (refused before anything is written).
    KeyboardInterrupt
        After the table of the finished runs has been written.
    """
    say = echo or (lambda m: print(m, file=sys.stderr))
    out = Path(out_dir)
    if client is None and not scheduler:
        _checked_workers(workers)  # before anything is written (a given cluster ignores it)
    require_dask()
    if client is None and scheduler:
        _checked_scheduler(scheduler)
    _prepare_out(spec, out, resume)
    todo = [r for r in spec.runs if not (resume and is_finished(out, r.run_id))]
    outcome = CampaignOutcome(out_dir=out, total=len(spec.runs), skipped=len(spec.runs) - len(todo))
    try:
        if todo:
            given = contextlib.nullcontext(client) if client is not None else None
            with given or _client(scheduler, workers, len(todo)) as active:
                check_single_threaded(
                    active, f"--scheduler {scheduler}" if scheduler and client is None else "the Dask cluster"
                )
                outcome.dashboard = active.dashboard_link
                allowed = _scheduler_allowed_failures(active)
                if allowed:
                    say(
                        f"the scheduler's allowed-failures is {allowed}: a run that kills its worker is tried "
                        f"{max(LOST_WORKER_DEATHS, allowed + 1)} times (0 gives the local cluster's 2)"
                    )
                say(
                    f"campaign {spec.name}: {len(todo)} run(s) to do ({outcome.skipped} done already); "
                    f"dashboard {outcome.dashboard}"
                )
                if warm:
                    outcome.warm_s = _warm(active, todo, say)
                _execute(active, spec, todo, out, outcome, progress, on_result)
    finally:
        outcome.rows = write_table(spec, out)
    return outcome


def _warm(client, todo: list[RunSpec], say) -> float:
    """One solver build per distinct problem, spread over the workers, and every worker warm.

    Problem i is built on worker i mod W; a worker left without one (more
    workers than problems) does the first problem's step from the cache.
    A cold worker's first run would otherwise also pay its imports and the
    solver's load (docs/campaigns.md, "Speed"), which a campaign of
    thousands of runs hardly sees but its speed-up on a small one does.
    """
    t0 = time.perf_counter()
    firsts: dict[str, RunSpec] = {}
    for run in todo:
        if run.fault is None:
            with contextlib.suppress(Exception):  # a run that cannot even parse reports it itself
                firsts.setdefault(problem_key(run), run)
    problems = list(firsts.values())
    present = sorted(client.scheduler_info(n_workers=-1).get("workers", {}))  # all: some versions list 5
    workers: list[str | None] = list(present) or [None]  # none yet: no restriction
    jobs = [(run, workers[i % len(workers)]) for i, run in enumerate(problems)]
    if problems:
        jobs += [(problems[0], w) for w in workers[len(problems) :]]
    futures = [
        client.submit(
            warm_solver,
            run,
            key=f"warm-{run.run_id}-{uuid.uuid4().hex[:8]}",
            pure=False,
            workers=None if w is None else [w],
            allow_other_workers=True,  # a worker that leaves meanwhile does not hold the warm-up up
        )
        for run, w in jobs
    ]
    for f in futures:
        with contextlib.suppress(Exception):
            f.result()
    wall = time.perf_counter() - t0
    where = f"on {len(present)} worker(s)" if present else "(no worker when the warm-up began)"
    say(f"solvers: {len(problems)} distinct problem(s) ready {where} in {wall:.1f} s")
    return wall


def _execute(
    client, spec: CampaignSpec, todo: list[RunSpec], out: Path, outcome: CampaignOutcome, progress: bool, on_result
) -> None:
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker
    from tqdm import tqdm

    t0 = time.perf_counter()
    by_key: dict[str, tuple[RunSpec, int]] = {}  # key -> (run, worker deaths counted before this submission)
    futures: dict[str, Any] = {}  # the unfinished ones: a finished result is dropped from the cluster at once
    # Keys unique to this call: a key just cancelled by an interrupted call may still be on the scheduler.
    token = uuid.uuid4().hex[:8]

    def submit(run: RunSpec, deaths: int) -> Any:
        key = f"run-{run.run_id}-{token}" + (f"-after{deaths}" if deaths else "")
        f = client.submit(execute_run, run, str(out), spec.logs, spec.plots, key=key, pure=False)
        by_key[f.key] = (run, deaths)
        futures[f.key] = f
        return f

    for run in todo:
        submit(run, 0)
    bar = tqdm(total=len(todo), file=sys.stderr, unit="run", desc=spec.name, disable=not progress, dynamic_ncols=True)
    pending = as_completed(list(futures.values()))
    try:
        for future in pending:
            run, deaths = by_key.pop(future.key)
            futures.pop(future.key, None)
            try:
                result = future.result()
                record, summary = result["record"], result["summary"]
                record["attempts"] = deaths + 1
            except KilledWorker as exc:
                # The scheduler tried it allowed_failures + 1 times, each on a worker that died.
                deaths += exc.allowed_failures + 1
                if deaths < LOST_WORKER_DEATHS:
                    pending.add(submit(run, deaths))
                    continue
                record, summary = _lost_record(run, deaths, _killed_text(exc, deaths), final=True), None
            except FutureCancelledError as exc:
                reason = getattr(exc, "reason", "unknown")
                record = _lost_record(run, deaths + 1, f"cancelled on the cluster (reason: {reason})", final=False)
                summary = None
            except Exception as exc:  # noqa: BLE001 - a lost connection, a pickling error
                error = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
                record, summary = _lost_record(run, deaths + 1, error, final=False), None
            write_record(out, run, record, summary)
            outcome.executed.append(run.run_id)
            bar.update(1)
            if on_result is not None:
                on_result(run, record)
    except KeyboardInterrupt:
        for f in futures.values():
            f.cancel()
        raise
    finally:
        bar.close()
        outcome.wall_s = time.perf_counter() - t0


def _killed_text(exc: Exception, deaths: int) -> str:
    last = getattr(getattr(exc, "last_worker", None), "address", "?")
    return (
        f"KilledWorker: its worker process died {deaths} time(s) while running it "
        f"(a crash such as a segfault, or out of memory); last worker {last}"
    )


def _lost_record(run: RunSpec, attempts: int, error: str, *, final: bool) -> dict[str, Any]:
    """The record of a run that came back without a result.

    ``final``: it killed its worker on every try, so ``--resume`` does not run
    it again; otherwise the worker or the cluster was lost under it, and it is.
    """
    return {
        "run_id": run.run_id,
        "seed": run.seed,
        "status": RunStatus.FAILED.value,
        "error": error,
        "lost_worker": final,
        "rerun_on_resume": not final,
        "attempts": attempts,
    }
