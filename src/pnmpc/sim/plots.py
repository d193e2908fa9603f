"""PNG pages of a run, in the style of the paper's Figs. 5-7.

Uses matplotlib's object API on an explicit Agg canvas
(``matplotlib.figure.Figure`` + ``FigureCanvasAgg``) and never imports
``pyplot``: no GUI backend is ever loaded, so it works headless, and the
process-wide backend is left alone (a user's own pyplot session keeps its
backend).  Every function takes the log as a dict of column
arrays (:func:`pnmpc.sim.read_log` or ``SimulationResult.log``).

* :func:`tracking_page` (Fig. 5): position against the reference (dashed),
  ``c_beta`` of every feature (one line each, with a legend) with
  ``cos(alpha)``, the propeller forces with their bounds, ``u = gamma_dot``
  per rotor with its constant bounds and the motor-torque bounds at the
  current forces (eq. 9, shaded), and a top view of the feature trajectories
  with the vehicle's and the reference's tracks;
* :func:`timing_page` (Fig. 7): position, ``c_beta`` and the solve time
  (trace and histogram);
* :func:`compare_page` (Fig. 6): position and attitude of run A next to run B.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..motor_model import constant_thrust_rate_bounds, thrust_rate_bounds

__all__ = ["compare_page", "timing_page", "tracking_page"]

_AXES = ("x", "y", "z")
_COLORS = ("tab:blue", "tab:orange", "tab:green")
_BOUND = dict(color="k", linestyle=":", linewidth=1.0)


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _cols(log: Mapping[str, np.ndarray], names) -> np.ndarray:
    return np.column_stack([np.asarray(log[c], dtype=float) for c in names])


def _count(log: Mapping[str, np.ndarray], prefix: str) -> int:
    return sum(1 for c in log if c.startswith(prefix) and c[len(prefix) :].isdigit())


def _position(ax, log, ref: bool = True) -> None:
    t = log["t"]
    for i, a in enumerate(_AXES):
        ax.plot(t, log[f"p{a}"], color=_COLORS[i], label=f"p{a}")
        if ref:
            ax.plot(t, log[f"ref_p{a}"], color=_COLORS[i], linestyle="--", linewidth=1.0, label=f"ref {a}")
    ax.set_ylabel("position [m]")
    ax.legend(ncol=6, fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)


def _feature_color(j: int) -> str:
    """The colour of feature j on every panel (``C3`` onwards: clear of the x/y/z colours)."""
    return f"C{(3 + j) % 10}"


def _c_beta(ax, log, cos_alpha: float) -> None:
    t = log["t"]
    P = _count(log, "cb")
    for j in range(P):
        ax.plot(t, log[f"cb{j + 1}"], color=_feature_color(j), linewidth=1.0, label=f"c_beta {j + 1}")
    ax.axhline(cos_alpha, color="r", linestyle="--", linewidth=1.0, label=f"cos(alpha) = {cos_alpha:.3f}")
    ax.set_ylabel("c_beta [-]")
    lo = min([cos_alpha - 0.05] + [float(np.nanmin(log[f"cb{j + 1}"])) for j in range(P) if len(t)])
    ax.set_ylim(max(lo - 0.02, -1.0), 1.005)
    ax.legend(fontsize=7, loc="lower left", ncol=min(P + 1, 5))
    ax.grid(alpha=0.3)


def _feature_tracks(ax, log) -> None:
    """Top view (x-y) of the true feature trajectories, the vehicle's track and the reference's."""
    P = sum(1 for c in log if c.startswith("feat") and c.endswith("_x") and c[4:-2].isdigit())
    for j in range(P):
        x, y = np.asarray(log[f"feat{j + 1}_x"], dtype=float), np.asarray(log[f"feat{j + 1}_y"], dtype=float)
        ax.plot(x, y, color=_feature_color(j), linewidth=1.0, label=f"feature {j + 1}")
        if x.size:
            ax.plot(x[0], y[0], "o", color=_feature_color(j), markersize=4)
            ax.plot(x[-1], y[-1], "x", color=_feature_color(j), markersize=5)
    ax.plot(log["px"], log["py"], color="k", linewidth=1.0, label="vehicle")
    ax.plot(log["ref_px"], log["ref_py"], color="k", linestyle="--", linewidth=0.8, label="reference")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("top view: features (o start, x end), vehicle, reference", fontsize=9)
    ax.legend(fontsize=7, loc="best", ncol=2)
    ax.grid(alpha=0.3)


def tracking_page(log: Mapping[str, np.ndarray], platform, path: str | Path, title: str = "") -> Path:
    """Fig. 5-style page; returns the PNG path.

    Parameters
    ----------
    log : mapping of column arrays
    platform : Platform
        For the bounds.
    path : output PNG
    title : str
    """
    n = platform.n_rotors
    t = np.asarray(log["t"], dtype=float)
    fig = _figure(13.0, 10.0)
    ncol_u = 2
    nrow_u = math.ceil(n / ncol_u)
    grid = fig.add_gridspec(1, 2, width_ratios=[1.6, 2.0])
    left = grid[0, 0].subgridspec(3, 1)
    right = grid[0, 1].subgridspec(nrow_u + 1, ncol_u, height_ratios=[1.0] * nrow_u + [1.6])
    ax_p = fig.add_subplot(left[0, 0])
    ax_c = fig.add_subplot(left[1, 0], sharex=ax_p)
    ax_g = fig.add_subplot(left[2, 0], sharex=ax_p)
    _position(ax_p, log)
    ax_p.set_title("position and reference (dashed)", fontsize=9)
    _c_beta(ax_c, log, platform.sensor.cos_fov)
    g_lo, g_hi = platform.thrust_bounds
    f = _cols(log, [f"f{i + 1}" for i in range(n)]) if len(t) else np.zeros((0, n))
    for i in range(n):
        ax_g.plot(t, f[:, i], linewidth=1.0, label=f"f{i + 1}")
    ax_g.axhline(float(g_lo.min()), **_BOUND)
    ax_g.axhline(float(g_hi.max()), **_BOUND, label="bounds")
    ax_g.set_ylabel("gamma [N]")
    ax_g.set_xlabel("t [s]")
    ax_g.legend(ncol=min(n + 1, 7), fontsize=7, loc="upper left")
    ax_g.grid(alpha=0.3)

    u_lo, u_hi = constant_thrust_rate_bounds(platform)
    u = _cols(log, [f"u{i + 1}" for i in range(n)]) if len(t) else np.zeros((0, n))
    share = None
    for i in range(n):
        # Own x axis (same range as the left column's): fewer ticks fit these narrower panels.
        ax = fig.add_subplot(right[i // ncol_u, i % ncol_u], sharey=share)
        share = share or ax
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        if len(t):
            ax.set_xlim(float(t[0]), float(t[-1]))
        if len(t):
            lo_k, hi_k = thrust_rate_bounds(platform, f)  # state-dependent, eq. 9, (K, n)
            ax.fill_between(t, lo_k[:, i], hi_k[:, i], color="0.88", label="eq. 9 at gamma")
        ax.plot(t, u[:, i], color="tab:purple", linewidth=0.8, label=f"u{i + 1}")
        ax.axhline(u_lo[i], **_BOUND)
        ax.axhline(u_hi[i], **_BOUND, label="constant bounds")
        ax.set_ylabel(f"u{i + 1} [N/s]")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
        if i >= n - ncol_u:
            ax.set_xlabel("t [s]")
    if _count(log, "cb"):
        _feature_tracks(fig.add_subplot(right[nrow_u, :]), log)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def timing_page(log: Mapping[str, np.ndarray], platform, path: str | Path, title: str = "") -> Path:
    """Fig. 7-style page: position, c_beta, solve time trace and histogram."""
    t = np.asarray(log["t"], dtype=float)
    fig = _figure(11.0, 8.5)
    grid = fig.add_gridspec(3, 2, width_ratios=[3.0, 1.0])
    ax_p = fig.add_subplot(grid[0, :])
    ax_c = fig.add_subplot(grid[1, :], sharex=ax_p)
    ax_t = fig.add_subplot(grid[2, 0], sharex=ax_p)
    ax_h = fig.add_subplot(grid[2, 1])
    _position(ax_p, log)
    _c_beta(ax_c, log, platform.sensor.cos_fov)
    solve = np.asarray(log["solve_ms"], dtype=float)
    ax_t.plot(t, solve, linewidth=0.6, label="solve (acados)")
    if "feedback_ms" in log:
        ax_t.plot(t, log["feedback_ms"], linewidth=0.6, label="feedback phase")
    period_ms = 1e3 * float(np.median(np.diff(t))) if t.size > 1 else None
    if period_ms:
        ax_t.axhline(period_ms, color="r", linestyle="--", linewidth=1.0, label=f"control period {period_ms:.3g} ms")
    ax_t.set_ylabel("time [ms]")
    ax_t.set_xlabel("t [s]")
    ax_t.legend(fontsize=7, loc="upper left")
    ax_t.grid(alpha=0.3)
    finite = solve[np.isfinite(solve)]
    if finite.size:
        ax_h.hist(finite, bins=50, color="tab:blue", alpha=0.8)
        med = float(np.median(finite))
        ax_h.axvline(med, color="k", linestyle="--", linewidth=1.0, label=f"median {med:.2f} ms")
        ax_h.axvline(float(np.percentile(finite, 99)), color="r", linestyle=":", linewidth=1.0, label="p99")
        ax_h.legend(fontsize=7)
    ax_h.set_xlabel("solve time [ms]")
    ax_h.set_ylabel("steps [-]")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def compare_page(
    log_a: Mapping[str, np.ndarray],
    log_b: Mapping[str, np.ndarray],
    path: str | Path,
    label_a: str = "A",
    label_b: str = "B",
    title: str = "",
) -> Path:
    """Fig. 6-style overlay: position and attitude of run A (left) and run B (right).

    The reference (black dashed) is each run's own; the tilt panel overlays
    both runs for a direct comparison.
    """
    fig = _figure(13.0, 8.5)
    grid = fig.add_gridspec(3, 2)
    axes = []
    for col, (log, label) in enumerate(((log_a, label_a), (log_b, label_b))):
        t = np.asarray(log["t"], dtype=float)
        ax_p = fig.add_subplot(grid[0, col])
        ax_e = fig.add_subplot(grid[1, col], sharex=ax_p)
        for i, a in enumerate(_AXES):
            ax_p.plot(t, log[f"p{a}"], color=_COLORS[i], label=f"p{a}")
            ax_p.plot(t, log[f"ref_p{a}"], color="k", linestyle="--", linewidth=0.9)
        ax_p.set_title(label, fontsize=10)
        ax_p.set_ylabel("position [m]")
        ax_p.legend(ncol=3, fontsize=7, loc="upper left")
        ax_p.grid(alpha=0.3)
        for i, a in enumerate(("roll", "pitch", "yaw")):
            ax_e.plot(t, np.degrees(log[a]), color=_COLORS[i], label=a)
        ax_e.axhline(0.0, color="k", linestyle="--", linewidth=0.9)
        ax_e.set_ylabel("attitude [deg]")
        ax_e.set_xlabel("t [s]")
        ax_e.legend(ncol=3, fontsize=7, loc="upper left")
        ax_e.grid(alpha=0.3)
        axes.append((ax_p, ax_e))
    # share the y ranges so the two columns are comparable at a glance
    for row in range(2):
        lo = min(axes[0][row].get_ylim()[0], axes[1][row].get_ylim()[0])
        hi = max(axes[0][row].get_ylim()[1], axes[1][row].get_ylim()[1])
        for col in range(2):
            axes[col][row].set_ylim(lo, hi)
    ax_d = fig.add_subplot(grid[2, 0])
    ax_k = fig.add_subplot(grid[2, 1])
    for log, label, style in ((log_a, label_a, "-"), (log_b, label_b, "--")):
        t = np.asarray(log["t"], dtype=float)
        ref = _cols(log, ["ref_px", "ref_py", "ref_pz"])
        p = _cols(log, ["px", "py", "pz"])
        ax_d.plot(t, np.linalg.norm(p - ref, axis=1), linestyle=style, label=label)
        ax_k.plot(t, np.degrees(np.hypot(log["roll"], log["pitch"])), linestyle=style, label=label)
    ax_d.set_ylabel("|p - p_ref| [m]")
    ax_d.set_xlabel("t [s]")
    ax_d.legend(fontsize=7)
    ax_d.grid(alpha=0.3)
    ax_k.set_ylabel("tilt [deg]")
    ax_k.set_xlabel("t [s]")
    ax_k.legend(fontsize=7)
    ax_k.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)
