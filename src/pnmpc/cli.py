"""The ``pnmpc`` command line.

::

    pnmpc simulate SCENARIO [--platform PRESET|FILE] [--duration S] [--seed N]
                            [--no-perception] [--engine builtin|mujoco] [--video] [--out DIR] [--quiet]
    pnmpc scenarios
    pnmpc platform show PRESET|FILE
    pnmpc compare RUN_A RUN_B [--out FILE]
    pnmpc bench [--json FILE] ...
    pnmpc campaign FILE [--out DIR] [--workers K] [--scheduler ADDRESS] [--resume] [--quiet]
    pnmpc campaign report DIR

User errors (a bad scenario or platform file, a missing file, a bad option)
print one line, ``pnmpc: error: <message>``, on stderr and exit with 2; no
traceback.  A run that diverges exits with 1, an interrupted one (Ctrl-C, or
SIGTERM: ``timeout``, ``kill``, a batch scheduler's time limit) with 130; both
leave their partial ``log.csv`` and ``summary.json``.  A second Ctrl-C within a
second of the first is ignored while the run closes its log, and an interrupted
command always exits with 130, never by the signal.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from ._c_stdout import c_stdout_to
from ._cli_text import campaign_plan_text, describe_platform, format_number, summary_text, torque_command_warning
from ._interrupts import interrupt_once, interrupts_received
from .errors import LogFormatError, PnmpcError, short_repr

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _UsageError(Exception):
    """argparse's complaint, turned into our one-line error."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        where = self.prog.removeprefix("pnmpc").strip()
        raise _UsageError(f"{where}: {message}" if where else message)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pnmpc",
        description="Perception-constrained, motor-level NMPC for multirotors: closed-loop simulations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    sim = sub.add_parser(
        "simulate",
        help="run a scenario in closed loop",
        description="Run a built-in scenario or a scenario file; write log.csv, summary.json and plots into --out.",
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="built-in scenario name (see `pnmpc scenarios`) or YAML file")
    sim.add_argument("--platform", metavar="PRESET|FILE", help="fly this platform instead of the scenario's")
    sim.add_argument("--duration", type=float, metavar="S", help="run length in s")
    sim.add_argument("--seed", type=int, metavar="N", help="seed of the camera and plant noise")
    sim.add_argument(
        "--no-perception", action="store_true", help="drop the field-of-view constraint and its cost term (ablation)"
    )
    sim.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output folder (default runs/<scenario>, with -<platform> and -no-perception "
        "appended when those are overridden)",
    )
    sim.add_argument(
        "--engine",
        choices=["builtin", "mujoco"],
        help="plant physics: the built-in CasADi model, or MuJoCo (the [mujoco] extra); "
        "default: the scenario's plant.engine",
    )
    sim.add_argument(
        "--video",
        action="store_true",
        help="also write video.mp4: onboard image with the detection beside a chase camera "
        "(the [mujoco] extra; a built-in-engine run is shown in a MuJoCo scene)",
    )
    sim.add_argument("--quiet", action="store_true", help="no progress bar")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    plat = sub.add_parser("platform", help="platform tools")
    plat_sub = plat.add_subparsers(dest="platform_command", metavar="SUBCOMMAND", parser_class=_Parser)
    show = plat_sub.add_parser("show", help="print a platform: G, its rank, hover forces, bounds")
    show.add_argument("platform", metavar="PRESET|FILE")

    cmp_ = sub.add_parser("compare", help="overlay two runs (Fig. 6 style)")
    cmp_.add_argument("run_a", type=Path, metavar="RUN_A", help="run folder (with log.csv)")
    cmp_.add_argument("run_b", type=Path, metavar="RUN_B", help="run folder (with log.csv)")
    cmp_.add_argument("--out", type=Path, metavar="FILE", help="PNG to write (default RUN_B/compare.png)")

    camp = sub.add_parser(
        "campaign",
        help="run a campaign of many runs on Dask, or `campaign report DIR`",
        description="Run a campaign file (or a built-in campaign) on a local Dask cluster or "
        "--scheduler; write DIR/campaign.parquet, campaign.csv and runs/<run_id>/.  "
        "`pnmpc campaign report DIR` draws its metrics against each axis.",
    )
    camp.add_argument(
        "target",
        nargs="+",
        metavar="FILE | report DIR",
        help="campaign file or built-in campaign name; or `report DIR`",
    )
    camp.add_argument("--out", type=Path, metavar="DIR", help="output folder (default runs/<campaign name>)")
    camp.add_argument("--workers", type=int, metavar="K", help="local worker processes (default: one per core)")
    camp.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    camp.add_argument("--resume", action="store_true", help="continue the campaign in --out: skip finished runs")
    camp.add_argument("--quiet", action="store_true", help="no progress bar")
    camp.add_argument(
        "--dry-run", action="store_true", help="check the file and say how many runs it makes (and how many are done)"
    )

    sub.add_parser("bench", help="performance benchmark (options: pnmpc bench --help)", add_help=False)
    return parser


# --------------------------------------------------------------------------- commands


def _default_out(scenario, args) -> Path:
    name = scenario.name
    if args.platform:
        name += f"-{scenario.platform.name}"
    if args.no_perception:
        name += "-no-perception"
    return Path("runs") / name


def _cmd_simulate(args) -> int:
    from .sim import Scenario, simulate
    from .sim.simulate import SimulationDivergedError

    scenario = Scenario.load(args.scenario)
    scenario = scenario.with_overrides(
        platform=args.platform,
        duration=args.duration,
        seed=args.seed,
        perception=False if args.no_perception else None,
    )
    if args.engine is not None:
        from dataclasses import replace

        from .sim.parts import PlantEngine

        scenario = replace(scenario, plant=replace(scenario.plant, engine=PlantEngine(args.engine)))
    out = args.out if args.out is not None else _default_out(scenario, args)
    if out.exists() and not out.is_dir():
        raise _UsageError(f"simulate: {out}: the output folder exists and is not a directory (give --out DIR)")
    from .agility import check_scenario

    warning = check_scenario(scenario)
    if warning:
        print(f"pnmpc: warning: {warning}", file=sys.stderr)
    if not args.quiet:
        print(f"pnmpc: {scenario.summary_line()} -> {out}", file=sys.stderr)
    started = time.time()
    try:
        out.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):  # this run's messages only (the redirection appends)
            (out / "acados.log").unlink(missing_ok=True)
        with c_stdout_to(out / "acados.log"):
            extra = {"video": True} if args.video else {}  # the plain call unless asked (tests fake simulate)
            result = simulate(scenario, out_dir=out, progress=not args.quiet, **extra)
    except KeyboardInterrupt:
        print(f"pnmpc: interrupted; {_what_was_written(out, started)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SimulationDivergedError as exc:
        print(f"pnmpc: error: {exc}; the partial log is in {out / 'log.csv'}", file=sys.stderr)
        return EXIT_FAILED
    except Exception:
        if not interrupts_received():
            raise
        # Ctrl-C inside Python code called back from C (CasADi) surfaces as a SystemError.
        print(f"pnmpc: interrupted; {_what_was_written(out, started)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(summary_text(result.summary))
    warning = torque_command_warning(result.summary)
    if warning:
        print(f"pnmpc: warning: {warning}", file=sys.stderr)
    print(f"wrote {out / 'log.csv'} and {out / 'summary.json'}")
    if args.video:
        print(f"video {out / 'video.mp4'}")
    for p in result.plots:
        print(f"plot  {p}")
    return EXIT_OK


def _what_was_written(out: Path, started: float) -> str:
    """Where the partial results of an interrupted run are (only what exists)."""
    log = out / "log.csv"
    try:
        fresh = log.is_file() and log.stat().st_mtime >= started - 1.0
    except OSError:
        fresh = False
    if fresh:
        summary = out / "summary.json"
        extra = f" and the summary in {summary}" if summary.is_file() else ""
        return f"the partial log is in {log}{extra}"
    try:
        present = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    except OSError:
        present = []
    stale = " (the log.csv there is from an earlier run)" if "log.csv" in present else ""
    held = f"; {out} holds {', '.join(present[:6])}{', ...' if len(present) > 6 else ''}" if present else ""
    return f"before the first control step (while the solver was built or loaded): nothing was logged{stale}{held}"


def _one_line(message: str, limit: int = 500) -> str:
    """The first line of a message, at most ``limit`` characters (later lines are details)."""
    lines = message.splitlines()
    text = lines[0] if lines else ""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _cmd_scenarios(args) -> int:
    from .sim import builtin_scenarios

    items = builtin_scenarios()
    width = max(map(len, items), default=0)
    for name, description in items.items():
        print(f"{name:<{width}}  {description}")
    return EXIT_OK


def _cmd_platform(args) -> int:
    from .platform import Platform

    if args.platform_command != "show":
        raise _UsageError("platform: give a subcommand: show PRESET|FILE")
    print(describe_platform(Platform.from_spec(args.platform)))
    return EXIT_OK


_COMPARE_COLUMNS = ("t", "px", "py", "pz", "ref_px", "ref_py", "ref_pz", "roll", "pitch", "yaw")
_MAX_SUMMARY_BYTES = 16 << 20
_MAX_PLOTTED = 1e9  # largest magnitude `compare` plots (m, rad, s)


def _load_run(folder: Path):
    import numpy as np

    from ._yaml_io import is_file, read_text_file
    from .sim import read_log

    log_file = folder / "log.csv"
    if not is_file(log_file):
        raise FileNotFoundError(f"{folder}: not a run folder (no log.csv)")
    log = read_log(log_file)
    for name in _COMPARE_COLUMNS:
        if name not in log:
            raise LogFormatError(f"{log_file}: not a pnmpc log: no column '{name}'")
        if log[name].dtype.kind != "f":
            raise LogFormatError(f"{log_file}: column '{name}' holds values that are not numbers")
        values = log[name][~np.isnan(log[name])]
        if values.size and not np.max(np.abs(values)) <= _MAX_PLOTTED:  # matplotlib fails on inf or 1e308
            raise LogFormatError(
                f"{log_file}: column '{name}' holds a value beyond {_MAX_PLOTTED:g} in magnitude; "
                "not a plottable run log"
            )
    summary = {}
    summary_file = folder / "summary.json"
    if is_file(summary_file):
        text = read_text_file(summary_file, LogFormatError, "run summary", limit=_MAX_SUMMARY_BYTES)
        try:
            summary = json.loads(text)
        except json.JSONDecodeError as exc:
            raise LogFormatError(f"{summary_file}: malformed JSON ({exc.msg})") from None
        except RecursionError:
            raise LogFormatError(f"{summary_file}: malformed JSON (nested too deeply)") from None
        if not isinstance(summary, dict):
            raise LogFormatError(f"{summary_file}: must hold a JSON object, got {type(summary).__name__}")
    return log, summary


def _label(folder: Path, summary: dict) -> str:
    if summary.get("platform"):
        mode = "" if summary.get("perception", True) else ", no perception"
        return f"{_text(summary.get('platform'))} ({_text(summary.get('scenario'))}{mode})"
    return str(folder)


def _text(value) -> str:
    """A summary value as a short label (bounded, one line)."""
    text = value if isinstance(value, str) else short_repr(value, 40)
    return _one_line(text, 60)


def _cmd_compare(args) -> int:
    from .sim.plots import compare_page

    log_a, sum_a = _load_run(args.run_a)
    log_b, sum_b = _load_run(args.run_b)
    out = args.out if args.out is not None else args.run_b / "compare.png"
    compare_page(
        log_a,
        log_b,
        out,
        label_a=_label(args.run_a, sum_a),
        label_b=_label(args.run_b, sum_b),
        title=f"{args.run_a} vs {args.run_b}",
    )
    for folder, s in ((args.run_a, sum_a), (args.run_b, sum_b)):
        if s:
            print(
                f"{_label(folder, s)}: position RMS {format_number(s.get('tracking_rms_3d_m'), '.3f', ' m')}, "
                f"tilt RMS {format_number(s.get('tilt_rms_deg'), '.2f', ' deg')}, min c_beta {format_number(s.get('min_c_beta'))}"
            )
    print(f"plot  {out}")
    return EXIT_OK


def _cmd_campaign(args) -> int:
    if args.target[0] == "report":
        if len(args.target) != 2:
            raise _UsageError("campaign report: give one campaign folder: pnmpc campaign report DIR")
        from .campaign.report import write_report

        for path in write_report(Path(args.target[1])):
            print(f"wrote {path}")
        return EXIT_OK
    if len(args.target) != 1:
        raise _UsageError("campaign: give one campaign file (or `report DIR`)")
    if args.workers is not None and args.workers < 1:
        raise _UsageError(f"campaign: --workers must be >= 1, got {args.workers}")
    from .campaign import load_campaign, run_campaign

    spec = load_campaign(args.target[0])
    out = args.out if args.out is not None else Path("runs") / spec.name
    if args.dry_run:
        print(campaign_plan_text(spec, out))
        return EXIT_OK
    try:
        outcome = run_campaign(
            spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, progress=not args.quiet
        )
    except KeyboardInterrupt:
        print(
            f"pnmpc: interrupted; the finished runs are in {out / 'campaign.csv'}; continue with --resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    c = outcome.counts()
    print(
        f"campaign {spec.name}: {outcome.total} runs ({outcome.skipped} done before, {len(outcome.executed)} now, "
        f"in {outcome.wall_s:.1f} s): {c['completed']} completed, {c['diverged']} diverged, {c['failed']} failed"
    )
    print(f"wrote {out / 'campaign.parquet'} and {out / 'campaign.csv'}")
    return EXIT_OK


# --------------------------------------------------------------------------- entry point


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.
    """
    program = argv is None  # the `pnmpc` command itself, not a call from Python
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bench":
        from . import bench  # lazy: the benchmark loads acados

        return int(bench.main(argv[1:]) or 0)
    parser = _build_parser()
    try:
        with interrupt_once(program, EXIT_INTERRUPTED):
            try:
                return _dispatch(parser, argv)
            except Exception:
                if not interrupts_received():
                    raise
                # The interrupt surfaced as another exception (raised inside a C callback).
                print("pnmpc: interrupted", file=sys.stderr)
                return EXIT_INTERRUPTED
    except KeyboardInterrupt:  # only if raised before the handler was installed, or outside the main thread
        print("pnmpc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _dispatch(parser: argparse.ArgumentParser, argv: list[str]) -> int:
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        handler = {
            "simulate": _cmd_simulate,
            "scenarios": _cmd_scenarios,
            "platform": _cmd_platform,
            "compare": _cmd_compare,
            "campaign": _cmd_campaign,
        }[args.command]
        return handler(args)
    except _UsageError as exc:
        print(f"pnmpc: error: {_one_line(str(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except (PnmpcError, OSError) as exc:
        if isinstance(exc, OSError) and exc.filename is None and not isinstance(exc, FileNotFoundError):
            raise  # not about a file the user named: a bug or the system, keep the traceback
        message = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            message = f"{exc.filename}: {exc.strerror or type(exc).__name__}"
        print(f"pnmpc: error: {_one_line(message) if message else type(exc).__name__}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("pnmpc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
