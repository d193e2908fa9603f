"""``pnmpc campaign report DIR``: the metrics against each axis, as PNG pages and a text summary.

For each axis of the campaign (the axis columns of ``campaign.parquet``) one
page ``DIR/report-<axis>.png`` with three panels against the axis value:

* success rate: the fraction of runs that completed with every feature in
  view throughout (``status == completed`` and ``time_out_of_view_s == 0``),
  and, dashed, the fraction that diverged (the vehicle was lost: flipped or
  through the ground);
* minimum ``c_beta`` (mean over the runs at that value, and the range);
* tracking RMS in x (mean and range).

A grid axis is plotted at its values; a random axis (more than
:data:`MAX_POINTS` distinct values) in :data:`MAX_POINTS` equal bins.  When
the campaign has both ``controller.perception`` values, every panel has one
line with and one without perception.  ``DIR/report.md`` holds the same
numbers as tables, and the marker speed reached before it was first lost
(``first_loss_marker_peak_speed_mps``).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from .table import METRIC_COLUMNS, RECORD_COLUMNS, read_table
from .worker import RunStatus

__all__ = ["MAX_POINTS", "axis_columns", "success", "write_report"]

#: An axis with more distinct values than this is binned.
MAX_POINTS = 8
_FIXED = {"run_id", "seed", "status", "error", *METRIC_COLUMNS, *RECORD_COLUMNS}


def axis_columns(rows: list[dict]) -> list[str]:
    """The axis columns of a table (every column that is not a fixed one), in order."""
    return [c for c in (rows[0] if rows else {}) if c not in _FIXED]


def success(row: dict) -> bool:
    """A run succeeded: it completed and never lost a feature from view."""
    t_out = row.get("time_out_of_view_s")
    return row.get("status") == RunStatus.COMPLETED.value and (t_out is None or t_out == 0.0)


def _number(v: Any) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def _groups(rows: list[dict], axis: str) -> tuple[list[str], list[float] | None, list[list[dict]]]:
    """Labels, x positions (None: categorical) and the rows of each point of ``axis``."""
    values = [r.get(axis) for r in rows]
    nums = [_number(v) for v in values]
    numeric = all(n is not None for n in nums) and not all(isinstance(v, bool) for v in values)
    distinct = sorted({v for v in values if v is not None}, key=lambda v: (str(type(v)), v if numeric else str(v)))
    if numeric and len(distinct) > MAX_POINTS:
        x = np.array(nums, dtype=float)
        edges = np.linspace(float(x.min()), float(x.max()), MAX_POINTS + 1)
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, MAX_POINTS - 1)
        groups = [[r for r, i in zip(rows, idx) if i == b] for b in range(MAX_POINTS)]
        centres = list(0.5 * (edges[:-1] + edges[1:]))
        labels = [f"{edges[b]:.3g}..{edges[b + 1]:.3g}" for b in range(MAX_POINTS)]
        keep = [i for i, g in enumerate(groups) if g]
        return [labels[i] for i in keep], [centres[i] for i in keep], [groups[i] for i in keep]
    groups = [[r for r in rows if r.get(axis) == v] for v in distinct]
    return [str(v) for v in distinct], ([float(v) for v in distinct] if numeric else None), groups


def _stat(rows: list[dict], col: str) -> tuple[float, float, float]:
    vals = [v for v in (_number(r.get(col)) for r in rows) if v is not None]
    if not vals:
        return (math.nan,) * 3
    return float(np.mean(vals)), float(np.min(vals)), float(np.max(vals))


def _modes(rows: list[dict]) -> list[tuple[str, list[dict]]]:
    with_p = [r for r in rows if r.get("perception") is True]
    without = [r for r in rows if r.get("perception") is False]
    if with_p and without:
        return [("with perception", with_p), ("without perception", without)]
    return [("all runs", rows)]


def _slug(axis: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", axis)


def _page(rows: list[dict], axis: str, path: Path, title: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    lines = [
        f"### {axis}",
        "",
        "| mode | value | runs | success | diverged | min c_beta (mean) | tracking RMS x (mean, m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, subset in _modes(rows):
        names, xs, groups = _groups(subset, axis)
        x = xs if xs is not None else list(range(len(names)))
        rate = [sum(success(r) for r in g) / len(g) for g in groups]
        diverged = [sum(r.get("status") == RunStatus.DIVERGED.value for r in g) / len(g) for g in groups]
        cb = [_stat(g, "min_c_beta") for g in groups]
        rms = [_stat(g, "tracking_rms_x_m") for g in groups]
        (line,) = axes[0].plot(x, rate, "o-", label=label)
        axes[0].plot(x, diverged, "x--", color=line.get_color(), label=f"{label}: diverged")
        for ax, st in ((axes[1], cb), (axes[2], rms)):
            mean = np.array([s[0] for s in st])
            ax.plot(x, mean, "o-", label=label)
            ax.fill_between(x, [s[1] for s in st], [s[2] for s in st], alpha=0.2)
        for n, g, r, d, c, e in zip(names, groups, rate, diverged, cb, rms):
            lines.append(f"| {label} | {n} | {len(g)} | {r:.2f} | {d:.2f} | {c[0]:.3f} | {e[0]:.3f} |")
        if xs is None:
            for ax in axes:
                ax.set_xticks(x, names)
    cos_alpha = next(
        (
            r["min_c_beta"] - r["c_beta_margin"]
            for r in rows
            if _number(r.get("min_c_beta")) is not None and _number(r.get("c_beta_margin")) is not None
        ),
        None,
    )
    if cos_alpha is not None:
        axes[1].axhline(cos_alpha, color="k", ls="--", lw=1, label="cos(alpha): edge of the view")
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].set_ylabel("fraction of runs: completed and in view (solid),\ndiverged (dashed)")
    axes[1].set_ylabel("min c_beta (mean, range)")
    axes[2].set_ylabel("tracking RMS x, m (mean, range)")
    for ax in axes:
        ax.set_xlabel(axis)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return lines + [""]


def _first_loss_lines(rows: list[dict]) -> list[str]:
    out = [
        "## When the marker was first lost",
        "",
        "| mode | runs | runs that lost it | diverged | lowest peak marker speed before a first loss (m/s) | median (m/s) |",
        "|---|---|---|---|---|---|",
    ]
    for label, subset in _modes(rows):
        speeds = [v for v in (_number(r.get("first_loss_marker_peak_speed_mps")) for r in subset) if v is not None]
        lost = sum(1 for r in subset if not success(r))
        diverged = sum(1 for r in subset if r.get("status") == "diverged")
        lo = f"{min(speeds):.2f}" if speeds else "never lost"
        med = f"{float(np.median(speeds)):.2f}" if speeds else "-"
        out.append(f"| {label} | {len(subset)} | {lost} | {diverged} | {lo} | {med} |")
    return out + [""]


def write_report(out_dir: str | Path) -> list[Path]:
    """Draw the report of the campaign in ``out_dir``; returns the files written.

    Raises
    ------
    CampaignError
        If ``out_dir`` holds no ``campaign.parquet``.
    """
    out = Path(out_dir)
    rows = read_table(out)
    counts = {s.value: sum(r.get("status") == s.value for r in rows) for s in RunStatus}
    headline = (
        f"{len(rows)} runs: {counts['completed']} completed, {counts['diverged']} diverged, "
        f"{counts['failed']} failed; {sum(success(r) for r in rows)} kept every feature in view."
    )
    md = [f"# Campaign report: {out}", "", headline, ""]
    md += _first_loss_lines(rows)
    written = []
    for axis in axis_columns(rows):
        if axis == "controller.perception":
            continue  # the lines of every page
        path = out / f"report-{_slug(axis)}.png"
        md += _page(rows, axis, path, f"{out.name}: metrics against {axis}")
        written.append(path)
    failed = [r for r in rows if r.get("status") == "failed"][:10]
    if failed:
        md += ["## Failed runs (first 10)", ""] + [f"- {r['run_id']} (seed {r['seed']}): {r['error']}" for r in failed]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return [*written, out / "report.md"]
