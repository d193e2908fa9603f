"""The campaign's records on disk and its table (``campaign.parquet``, ``campaign.csv``).

Each finished run leaves ``DIR/runs/<run_id>/summary.json`` (what
:func:`pnmpc.sim.simulate` summarised; for a run that produced none, its
status and error) and ``run.json`` (the run's axes, seed, status, error,
timings and resolved scenario).  Both are written by the client, each to a
temporary name and then renamed, so a record on disk is always whole and
``--resume`` can trust it.  The table is rebuilt from the records, one row per
finished run of the current campaign file.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..sim.summary import write_summary
from .spec import CampaignSpec, RunSpec
from .worker import RunStatus

__all__ = ["CAMPAIGN_MARK", "METRIC_COLUMNS", "read_record", "read_table", "table_rows", "write_record", "write_table"]

#: The file that marks a folder as a campaign's output (its name, source, axes; written at the start).
CAMPAIGN_MARK = "campaign.json"

#: Summary metrics of the table: column -> path in ``summary.json``.
METRIC_COLUMNS: Mapping[str, tuple[str, ...]] = {
    "perception": ("perception",),
    "min_c_beta": ("min_c_beta",),
    "c_beta_margin": ("c_beta_margin",),
    "time_out_of_view_s": ("time_out_of_view_s",),
    "tracking_rms_x_m": ("tracking_rms_x_m",),
    "tracking_rms_3d_m": ("tracking_rms_3d_m",),
    "tilt_max_deg": ("tilt_max_deg",),
    "torque_command_outside_steps": ("torque_command_outside_steps",),
    "torque_peak_use": ("torque_peak_use",),
    "fallback_steps": ("fallback_steps",),
    "solve_ms_median": ("solve_ms", "median"),
    "solve_ms_p99": ("solve_ms", "p99"),
    "marker_peak_speed_mps": ("marker_peak_speed_mps",),
    "simulated_s": ("simulated_s",),
    "real_time_factor": ("real_time_factor",),
}
#: Columns from ``run.json``: when the view was first lost (:func:`pnmpc.campaign.worker.first_loss`),
#: and the run's bookkeeping.
RECORD_COLUMNS = (
    "first_loss_t_s",
    "first_loss_marker_peak_speed_mps",
    "simulate_wall_s",
    "rerun_wall_s",
    "task_wall_s",
    "attempts",
    "worker",
)


def run_folder(out_dir: Path, run_id: str) -> Path:
    return Path(out_dir) / "runs" / run_id


def write_json_atomically(path: Path, data: Mapping[str, Any]) -> None:
    """``data`` as JSON at ``path``, through a temporary file and a rename: never half written."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write_summary(tmp, data)  # NaN as null, numpy scalars as numbers
    os.replace(tmp, path)


def write_record(out_dir: Path, run: RunSpec, record: Mapping[str, Any], summary: Mapping[str, Any] | None) -> None:
    """Store a finished run: ``summary.json`` then ``run.json`` (the mark of a finished run)."""
    folder = run_folder(out_dir, run.run_id)
    folder.mkdir(parents=True, exist_ok=True)
    if summary is None:
        summary = {"status": record["status"], "error": record.get("error", ""), "seed": run.seed}
    write_json_atomically(folder / "summary.json", summary)
    full = {**record, "axes": run.axes, "seed": run.seed, "scenario": run.scenario_data, "source": run.source}
    write_json_atomically(folder / "run.json", full)


def read_record(out_dir: Path, run_id: str) -> tuple[dict | None, dict | None]:
    """``(run.json, summary.json)`` of a run, or ``(None, None)`` if it has not finished."""
    folder = run_folder(out_dir, run_id)
    try:
        record = json.loads((folder / "run.json").read_text())
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None, None
    if not isinstance(record, dict) or record.get("status") not in {s.value for s in RunStatus}:
        return None, None
    return record, summary if isinstance(summary, dict) else {}


def is_finished(out_dir: Path, run_id: str) -> bool:
    """Whether ``--resume`` may skip the run: it has a whole record, not one of a dead worker or cluster."""
    record, _ = read_record(out_dir, run_id)
    return record is not None and not record.get("rerun_on_resume", False)


def _dig(summary: Mapping[str, Any], path: Sequence[str]) -> Any:
    node: Any = summary
    for p in path:
        if not isinstance(node, Mapping) or p not in node:
            return None
        node = node[p]
    return node


def _cell(value: Any) -> Any:
    """An axis value as a table cell: scalars as they are, anything else as JSON text."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value)


def table_rows(spec: CampaignSpec, out_dir: Path) -> list[dict[str, Any]]:
    """One row per finished run of ``spec``, in the campaign's run order.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign whose runs are looked up.
    out_dir : Path
        The campaign's output folder (its ``runs/<run_id>/`` records); a run without a whole record is left out.
    """
    rows = []
    for run in spec.runs:
        record, summary = read_record(out_dir, run.run_id)
        if record is None:
            continue
        row: dict[str, Any] = {"run_id": run.run_id}
        row.update({k: _cell(run.axes.get(k)) for k in spec.axis_keys})
        row.update({"seed": run.seed, "status": record["status"], "error": record.get("error", "")})
        row.update({col: _dig(summary or {}, path) for col, path in METRIC_COLUMNS.items()})
        if row["perception"] is None:
            row["perception"] = bool(_dig(run.scenario_data, ("controller", "perception")) is not False)
        row.update({col: record.get(col) for col in RECORD_COLUMNS})
        rows.append(row)
    return rows


def _columns(spec: CampaignSpec) -> list[str]:
    return ["run_id", *spec.axis_keys, "seed", "status", "error", *METRIC_COLUMNS, *RECORD_COLUMNS]


def _pyarrow():
    """``(pyarrow, pyarrow.parquet)``, or say which extra installs them."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        from ..errors import CampaignError

        raise CampaignError("campaign tables need pyarrow, which is missing: pip install 'pnmpc[campaign]'") from None
    return pa, pq


def write_table(spec: CampaignSpec, out_dir: Path) -> list[dict[str, Any]]:
    """Write ``campaign.parquet`` and ``campaign.csv`` from the records; returns the rows.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign whose finished runs make the rows (:func:`table_rows`).
    out_dir : Path
        The campaign's output folder, which must exist; both tables are written into it.
    """
    pa, pq = _pyarrow()

    out_dir = Path(out_dir)
    rows = table_rows(spec, out_dir)
    names = _columns(spec)
    arrays = {}
    for name in names:
        values = [r.get(name) for r in rows]
        values = [None if isinstance(v, float) and math.isnan(v) else v for v in values]
        try:
            arrays[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types in one axis: its text
            arrays[name] = pa.array([None if v is None else str(v) for v in values], type=pa.string())
    table = pa.table(arrays)
    tmp = out_dir / ".campaign.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, out_dir / "campaign.parquet")
    tmp = out_dir / ".campaign.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow(["" if r.get(n) is None else _csv_text(r.get(n)) for n in names])
    os.replace(tmp, out_dir / "campaign.csv")
    return rows


def _csv_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def read_table(out_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of ``DIR/campaign.parquet`` as dicts.

    Parameters
    ----------
    out_dir : str or Path
        The campaign's output folder ``DIR``; without a ``campaign.parquet`` a :class:`CampaignError` is raised.
    """
    _, pq = _pyarrow()

    path = Path(out_dir) / "campaign.parquet"
    if not path.is_file():
        from ..errors import CampaignError

        if (Path(out_dir) / CAMPAIGN_MARK).exists():  # started, stopped before its table was written
            raise CampaignError(
                f"{out_dir}: no campaign.parquet yet; finish the campaign with "
                f"`pnmpc campaign FILE --out {out_dir} --resume`"
            )
        raise CampaignError(f"{out_dir}: no campaign.parquet (run `pnmpc campaign FILE --out {out_dir}` first)")
    return pq.read_table(path).to_pylist()
