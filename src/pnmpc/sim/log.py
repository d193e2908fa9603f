"""The run log (``log.csv``), its reader, and the run summary (``summary.json``).

``log.csv`` has one row per control step.  Its first columns are exactly those
of ``docs/formats.md``, in this order::

    t, px py pz vx vy vz roll pitch yaw wx wy wz, f1..fn, u1..un, tau1..taun,
    cb1..cbP, ref_px ref_py ref_pz, feat1_x feat1_y feat1_z ..., solve_ms, status

* the state, ``f`` (true propeller forces, N) and ``cb`` (``c_beta``
  recomputed from the true pose and the true feature) are the plant's at ``t``;
* ``u`` (N/s) is the controller's ``gamma_dot`` for the period from ``t``;
  ``tau`` (N m) the motor torques actually held (after saturation);
* ``ref_p*`` is the reference at node 0, ``feat*`` the true feature positions.

Extra columns follow, after ``status``::

    est1_x est1_y est1_z ...         predictor estimate of each feature at t, m
    est1_vx est1_vy est1_vz ...      and of its velocity, m/s
    featv1_x featv1_y featv1_z ...   true feature velocity, m/s
    ax ay az                         true world acceleration at t (plant), m/s^2
    speed1..speedn                   rotor speeds, rad/s
    tau_cmd1..tau_cmdn               torques the controller commanded, N m (tau1..taun: what the plant applied)
    tau_excess                       how far the plan's first torque lay outside the motor's range before
                                     the controller's guard clamped it, N m (0 when it was inside)
    ref_vx ref_vy ref_vz             reference velocity at node 0, m/s
    feedback_ms step_ms qp_iter slack
    fallback                         why the step fell back ("none" when it did not)
    n_meas                           camera measurements delivered this step
    meas_age1..meas_ageP             time since the capture of each feature's last fused measurement, s

and, with ``camera.model: rendered``, the camera's per-frame record
(:mod:`pnmpc.perception.rendered`; NaN on steps without a frame)::

    frame                            1 on steps where a frame was rendered
    det1 det1_u1 det1_v1 .. det1_v4  tag detected (1/0), its corners, px
    det1_reproj_px det1_pos_err_m det1_rot_err_deg   pose fit and error against ground truth

The writer opens the file line-buffered, so every row is on disk as soon as it
is written: a run that crashes or is interrupted leaves a readable log.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .._yaml_io import read_text_file
from ..errors import LogFormatError
from ..model import constant_thrust_rate_bounds

__all__ = ["LogColumns", "LogWriter", "RunLog", "read_log", "summarize", "write_summary"]

#: Rows per block of :class:`RunLog`'s in-memory buffer (it grows one block at a time).
LOG_CHUNK_ROWS = 4096
#: Largest ``log.csv`` that :func:`read_log` reads, in bytes (about 200 000 rows of a quadrotor run).
MAX_LOG_BYTES = 256 << 20
#: Longest line of ``log.csv`` that :func:`read_log` accepts, in bytes.
MAX_LOG_LINE_BYTES = 1 << 20

STATUS_COLUMN = "status"
_TEXT_COLUMNS = ("status", "fallback")
_BODY = ("px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz")


@dataclass(frozen=True)
class LogColumns:
    """Column names of ``log.csv`` for ``n`` rotors and ``P`` features.

    ``source`` names the feature source's own columns
    (:attr:`pnmpc.sim.parts.FeatureSource.log_columns`, e.g. the rendered
    camera's per-frame detection record), appended last.
    """

    n_rotors: int
    n_features: int
    source: tuple[str, ...] = ()

    @cached_property
    def core(self) -> tuple[str, ...]:
        """The ``docs/formats.md`` columns, in order (``status`` last)."""
        n, P = self.n_rotors, self.n_features
        cols = ["t", *_BODY]
        cols += [f"f{i + 1}" for i in range(n)]
        cols += [f"u{i + 1}" for i in range(n)]
        cols += [f"tau{i + 1}" for i in range(n)]
        cols += [f"cb{j + 1}" for j in range(P)]
        cols += ["ref_px", "ref_py", "ref_pz"]
        cols += [f"feat{j + 1}_{a}" for j in range(P) for a in "xyz"]
        cols += ["solve_ms", STATUS_COLUMN]
        return tuple(cols)

    @cached_property
    def extra(self) -> tuple[str, ...]:
        """Columns appended after the conventions' ones."""
        n, P = self.n_rotors, self.n_features
        cols = [f"est{j + 1}_{a}" for j in range(P) for a in "xyz"]
        cols += [f"est{j + 1}_v{a}" for j in range(P) for a in "xyz"]
        cols += [f"featv{j + 1}_{a}" for j in range(P) for a in "xyz"]
        cols += ["ax", "ay", "az"]
        cols += [f"speed{i + 1}" for i in range(n)]
        cols += [f"tau_cmd{i + 1}" for i in range(n)]
        cols += ["tau_excess"]
        cols += ["ref_vx", "ref_vy", "ref_vz"]
        cols += ["feedback_ms", "step_ms", "qp_iter", "slack", "fallback", "n_meas"]
        cols += [f"meas_age{j + 1}" for j in range(P)]
        cols += list(self.source)
        return tuple(cols)

    @cached_property
    def names(self) -> tuple[str, ...]:
        """Every column, in file order."""
        return self.core + self.extra

    @cached_property
    def numeric(self) -> tuple[str, ...]:
        """The numeric columns, in file order."""
        return tuple(c for c in self.names if c not in _TEXT_COLUMNS)

    @cached_property
    def index(self) -> dict[str, int]:
        """Position of each numeric column in a numeric row."""
        return {c: i for i, c in enumerate(self.numeric)}

    def group(self, prefix: str, count: int, suffix: str = "") -> list[str]:
        """E.g. ``group("f", 4)`` -> ``["f1", "f2", "f3", "f4"]``."""
        return [f"{prefix}{i + 1}{suffix}" for i in range(count)]


def _fmt(v: float) -> str:
    if v != v:  # NaN
        return "nan"
    return f"{v:.10g}"


class LogWriter:
    """Writes ``log.csv`` row by row, line-buffered (each row reaches the OS at once).

    Parameters
    ----------
    path : Path
    columns : LogColumns
    """

    def __init__(self, path: Path, columns: LogColumns):
        self.path = Path(path)
        self.columns = columns
        self._file = open(self.path, "w", buffering=1, newline="")
        self._file.write(",".join(columns.names) + "\n")
        self._order = [(columns.index[c] if c not in _TEXT_COLUMNS else c) for c in columns.names]
        # One %-format per row: '%.10g' writes a float exactly as _fmt does (nan, inf, -0 included),
        # at a fraction of the cost of one format() call per value.
        self._numeric_order = np.array([o for o in self._order if not isinstance(o, str)], dtype=np.intp)
        self._text_slots = [(i, o) for i, o in enumerate(self._order) if isinstance(o, str)]
        self._line = ",".join("%s" if isinstance(o, str) else "%.10g" for o in self._order) + "\n"
        self.rows = 0

    def write(self, numeric: np.ndarray, text: Mapping[str, str]) -> None:
        """Write one row: ``numeric`` in :attr:`LogColumns.numeric` order, and the text columns."""
        values = np.asarray(numeric, dtype=float)[self._numeric_order].tolist()
        for i, name in self._text_slots:
            values.insert(i, text[name])
        self._file.write(self._line % tuple(values))
        self.rows += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RunLog:
    """The log of one run in memory, optionally mirrored to ``log.csv`` as it grows.

    The numeric rows live in blocks of at most :data:`LOG_CHUNK_ROWS` rows,
    allocated as the rows arrive: the memory follows the rows actually
    logged, never the expected length of the run.

    Parameters
    ----------
    columns : LogColumns
    capacity : int
        Expected number of rows; only sizes the first block (at most
        :data:`LOG_CHUNK_ROWS` rows).
    path : Path, optional
        Where to write ``log.csv``; None keeps it in memory only.
    """

    def __init__(self, columns: LogColumns, capacity: int, path: Path | None = None):
        self.columns = columns
        width = len(columns.numeric)
        first = int(min(max(1, capacity), LOG_CHUNK_ROWS)) if isinstance(capacity, (int, np.integer)) else 1
        self._blocks: list[np.ndarray] = [np.full((first, width), np.nan)]
        self._filled = 0  # rows used in the last block
        self._text: dict[str, list[str]] = {c: [] for c in _TEXT_COLUMNS}
        self.n_rows = 0
        self.writer = LogWriter(path, columns) if path is not None else None

    def new_row(self) -> np.ndarray:
        """A NaN-filled numeric row to fill in (numeric column order)."""
        return np.full(len(self.columns.numeric), np.nan)

    def append(self, numeric: np.ndarray, status: str, fallback: str) -> None:
        """Store one row and write it to the file (if any)."""
        block = self._blocks[-1]
        if self._filled == block.shape[0]:
            block = np.full((LOG_CHUNK_ROWS, block.shape[1]), np.nan)
            self._blocks.append(block)
            self._filled = 0
        block[self._filled] = numeric
        self._filled += 1
        text = {"status": status, "fallback": fallback}
        for k, v in text.items():
            self._text[k].append(v)
        self.n_rows += 1
        if self.writer is not None:
            self.writer.write(numeric, text)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column as an array of length ``n_rows`` (text columns as str arrays)."""
        blocks = self._blocks[:-1] + [self._blocks[-1][: self._filled]]
        data = np.concatenate(blocks, axis=0) if len(blocks) > 1 else blocks[0]
        out = {c: data[:, i].copy() for c, i in self.columns.index.items()}
        for c in _TEXT_COLUMNS:
            out[c] = np.array(self._text[c], dtype=str)
        return out


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``log.csv`` into a dict of column arrays.

    Text columns (``status``, ``fallback``) come back as str arrays, all others
    as float.  A last line cut short by a crash is skipped.  The file must be a
    regular file of at most :data:`MAX_LOG_BYTES` bytes of UTF-8 text, with
    lines of at most :data:`MAX_LOG_LINE_BYTES` bytes.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    LogFormatError
        (a ``ValueError``) If it has no header, is not a regular file, is too
        large, is not UTF-8 or is not CSV; the message names the file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    text = read_text_file(path, LogFormatError, "log file", limit=MAX_LOG_BYTES)
    lines = text.splitlines()
    for number, line in enumerate(lines, start=1):
        if len(line) > MAX_LOG_LINE_BYTES:
            raise LogFormatError(
                f"{path}: line {number} is too long ({len(line)} characters; at most {MAX_LOG_LINE_BYTES})"
            )
    try:
        reader = csv.reader(lines)
        try:
            header = next(reader)
        except StopIteration:
            raise LogFormatError(f"{path}: empty log file (no header)") from None
        rows = [r for r in reader if len(r) == len(header)]
    except csv.Error as exc:
        raise LogFormatError(f"{path}: not a CSV log ({str(exc)[:80]})") from None
    if len(set(header)) != len(header):
        raise LogFormatError(f"{path}: the header repeats a column name")
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        col = [r[i] for r in rows]
        if name in _TEXT_COLUMNS:
            out[name] = np.array(col, dtype=str)
        else:
            try:
                out[name] = np.array([float(v) for v in col])
            except ValueError:
                out[name] = np.array(col, dtype=str)
    return out


# --------------------------------------------------------------------------- summary


def _stats(a: np.ndarray) -> dict[str, float | None]:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": None, "p99": None, "max": None, "mean": None}
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(np.max(a)),
        "mean": float(np.mean(a)),
    }


def _rms(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return None
    return float(np.sqrt(np.mean(a**2)))


def _minimum(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.min(a)) if a.size else None


def model_acceleration(platform, log: Mapping[str, np.ndarray]) -> np.ndarray:
    """World acceleration from the logged attitude and forces through the model, (K, 3), m/s^2.

    Evaluates :func:`pnmpc.state_derivative`'s CasADi function once, mapped
    over all rows.
    """
    from ..model import _numeric_functions

    n = platform.n_rotors
    K = len(log["t"])
    if K == 0:
        return np.zeros((0, 3))
    x = np.vstack([np.column_stack([log[c] for c in _BODY]).T, np.vstack([log[f"f{i + 1}"] for i in range(n)])])
    f = _numeric_functions(platform, 0)[0]
    xdot = np.asarray(f.map(K)(x, np.zeros((n, K)), np.zeros((0, K))))
    return xdot[3:6].T


def summarize(
    log: Mapping[str, np.ndarray],
    *,
    platform,
    scenario_name: str,
    seed: int,
    perception: bool,
    status: str,
    wall_time_s: float,
    reference_offset: Sequence[float] | None = None,
    reference_features: Sequence[int] | None = None,
    settle_s: float = 0.5,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The run summary (what ``summary.json`` holds).

    Parameters
    ----------
    log : mapping
        Column arrays (:meth:`RunLog.arrays` or :func:`read_log`).
    platform : Platform
    scenario_name, seed, perception, status
        Recorded as they are.  ``status`` is ``"completed"``,
        ``"interrupted"`` or ``"failed: <error>"``.
    wall_time_s : float
        Wall time of the run, s (for the real-time factor).
    reference_offset : (3,), optional
        For ``follow_feature`` and ``follow_centroid``: the offset, to report
        the RMS against the *true* feature (or centroid) as well.
    reference_features : sequence of int, optional
        The 0-based features whose centroid the reference follows (one for
        ``follow_feature``, all for ``follow_centroid``); default ``[0]``.
    settle_s : float
        The "after the first ... s" figures start here, s.

    Returns
    -------
    dict
        JSON-serialisable.  Quantities end in their unit (``_m``, ``_s``,
        ``_ms``, ``_deg``); ``*_use`` are fractions of the bound range
        (0 at the lower bound, 1 at the upper).
    """
    t = np.asarray(log["t"], dtype=float)
    K = t.size
    n = platform.n_rotors
    P = len([c for c in log if c.startswith("cb") and c[2:].isdigit()])
    cos_alpha = platform.sensor.cos_fov
    dt = float(np.median(np.diff(t))) if K > 1 else 0.0
    after = t >= settle_s
    out: dict[str, Any] = {
        "scenario": scenario_name,
        "platform": platform.name,
        "seed": int(seed),
        "perception": bool(perception),
        "status": status,
        "steps": int(K),
        "simulated_s": float(t[-1] + dt) if K else 0.0,
        "cos_alpha": cos_alpha,
        "fov_half_angle_deg": math.degrees(platform.sensor.fov_half_angle),
    }
    # perception
    if P:
        cb = np.column_stack([log[f"cb{j + 1}"] for j in range(P)])
        cb_min = cb.min(axis=1)
        out["min_c_beta"] = _minimum(cb_min)
        out["min_c_beta_after_settle"] = _minimum(cb_min[after])
        out["settle_s"] = settle_s
        out["c_beta_margin"] = None if out["min_c_beta"] is None else out["min_c_beta"] - cos_alpha
        out["c_beta_margin_after_settle"] = (
            None if out["min_c_beta_after_settle"] is None else out["min_c_beta_after_settle"] - cos_alpha
        )
        out["min_c_beta_per_feature"] = [_minimum(cb[:, j]) for j in range(P)]
        out["min_c_beta_after_settle_per_feature"] = [_minimum(cb[after, j]) for j in range(P)]
        # A step counts as out of view when any feature is outside the cone (the "all features" figure);
        # the per-feature figures count each feature's own steps outside.
        outside = cb < cos_alpha
        out_of_view = outside.any(axis=1)
        out["time_out_of_view_s"] = float(out_of_view.sum() * dt)
        out["time_out_of_view_after_settle_s"] = float((out_of_view & after).sum() * dt)
        out["time_out_of_view_per_feature_s"] = [float(outside[:, j].sum() * dt) for j in range(P)]
        out["time_out_of_view_after_settle_per_feature_s"] = [
            float((outside[:, j] & after).sum() * dt) for j in range(P)
        ]
        speeds = [
            np.linalg.norm(np.column_stack([log[f"featv{j + 1}_{a}"] for a in "xyz"]), axis=1)
            for j in range(P)
            if f"featv{j + 1}_x" in log
        ]
        out["marker_peak_speed_mps"] = float(max(s.max() for s in speeds)) if speeds and K else None
    if "frame" in log:  # the rendered camera's per-frame record
        from ..perception.rendered import detection_figures

        out.update(detection_figures(log, P, _stats))
    # actuators
    f = np.column_stack([log[f"f{i + 1}"] for i in range(n)]) if K else np.zeros((0, n))
    tau = np.column_stack([log[f"tau{i + 1}"] for i in range(n)]) if K else np.zeros((0, n))
    u = np.column_stack([log[f"u{i + 1}"] for i in range(n)]) if K else np.zeros((0, n))
    g_lo, g_hi = platform.thrust_bounds
    t_lo, t_hi = platform.torque_bounds
    u_lo, u_hi = constant_thrust_rate_bounds(platform)
    tol = 1e-9
    if K:
        f_use = (f - g_lo) / (g_hi - g_lo)
        tau_use = (tau - t_lo) / (t_hi - t_lo)
        u_use = (u - u_lo) / (u_hi - u_lo)
        out["thrust_N"] = {
            "min": float(f.min()),
            "max": float(f.max()),
            "bound_min": float(g_lo.min()),
            "bound_max": float(g_hi.max()),
        }
        out["thrust_peak_use"] = float(f_use.max())
        out["thrust_low_use"] = float(f_use.min())
        out["thrust_within_limits"] = bool(np.all(f >= g_lo - tol) and np.all(f <= g_hi + tol))
        out["torque_Nm"] = {
            "min": float(tau.min()),
            "max": float(tau.max()),
            "bound_min": float(t_lo.min()),
            "bound_max": float(t_hi.max()),
        }
        out["torque_peak_use"] = float(tau_use.max())
        out["torque_low_use"] = float(tau_use.min())
        out["torque_within_limits"] = bool(np.all(tau >= t_lo - tol) and np.all(tau <= t_hi + tol))
        out["u_peak_use"] = float(np.nanmax(u_use))
        out["u_low_use"] = float(np.nanmin(u_use))
        if "tau_cmd1" in log:
            out.update(_torque_command_figures(log, tau, t_lo, t_hi))
    # tracking
    if K:
        p = np.column_stack([log["px"], log["py"], log["pz"]])
        ref = np.column_stack([log["ref_px"], log["ref_py"], log["ref_pz"]])
        err = p - ref
        out["tracking_rms_x_m"] = _rms(err[:, 0])
        out["tracking_rms_y_m"] = _rms(err[:, 1])
        out["tracking_rms_z_m"] = _rms(err[:, 2])
        out["tracking_rms_3d_m"] = _rms(np.linalg.norm(err, axis=1))
        out["tracking_rms_x_after_settle_m"] = _rms(err[after, 0])
        out["tracking_rms_3d_after_settle_m"] = _rms(np.linalg.norm(err[after], axis=1))
        if reference_offset is not None and P:
            followed = list(reference_features) if reference_features is not None else [0]
            true_ref = np.mean(
                [np.column_stack([log[f"feat{j + 1}_{a}"] for a in "xyz"]) for j in followed], axis=0
            ) + np.asarray(reference_offset)
            e2 = p - true_ref
            out["tracking_rms_x_true_m"] = _rms(e2[:, 0])
            out["tracking_rms_3d_true_m"] = _rms(np.linalg.norm(e2, axis=1))
        tilt = np.degrees(np.sqrt(log["roll"] ** 2 + log["pitch"] ** 2))
        out["tilt_rms_deg"] = _rms(tilt)
        out["tilt_max_deg"] = float(tilt.max())
        if "ax" in log:
            a_log = np.column_stack([log["ax"], log["ay"], log["az"]])
            a_model = model_acceleration(platform, log)
            out["accel_model_error_median_mps2"] = float(np.median(np.linalg.norm(a_log - a_model, axis=1)))
    # timing
    for name in ("solve_ms", "feedback_ms", "step_ms"):
        if name in log:
            out[name] = _stats(log[name])
    statuses, counts = np.unique(np.asarray(log.get("status", np.array([], dtype=str))), return_counts=True)
    out["status_counts"] = {str(s): int(c) for s, c in zip(statuses, counts)}
    out["fallbacks"] = {s: c for s, c in out["status_counts"].items() if s.startswith("fallback")}
    out["fallback_steps"] = int(sum(out["fallbacks"].values()))
    if "fallback" in log:
        reasons, rc = np.unique(log["fallback"], return_counts=True)
        out["fallback_reasons"] = {str(r): int(c) for r, c in zip(reasons, rc) if r != "none"}
    out["wall_time_s"] = float(wall_time_s)
    out["real_time_factor"] = float(out["simulated_s"] / wall_time_s) if wall_time_s > 0 else None
    if extra:
        out.update(extra)
    return out


# A command counts as outside the motor's range beyond this fraction of torque_max (docs/formats.md).
TORQUE_OUTSIDE_TOLERANCE = 0.01


def _torque_command_figures(log: Mapping[str, np.ndarray], applied: np.ndarray, t_lo, t_hi) -> dict[str, Any]:
    """What the controller commanded against the motor's range, and what the plant saturated.

    A step's command is outside when the commanded torque, or the plan's own
    torque before the controller's guard (``tau_excess``), left
    ``[torque_min, torque_max]`` by more than ``TORQUE_OUTSIDE_TOLERANCE *
    torque_max``.
    """
    n = applied.shape[1]
    cmd = np.column_stack([log[f"tau_cmd{i + 1}"] for i in range(n)])
    beyond = np.max(np.maximum(np.maximum(t_lo - cmd, cmd - t_hi), 0.0), axis=1)
    if "tau_excess" in log:
        beyond = np.maximum(beyond, np.asarray(log["tau_excess"], dtype=float))
    outside = beyond > TORQUE_OUTSIDE_TOLERANCE * float(np.max(t_hi))
    K = max(len(cmd), 1)
    return {
        "torque_command_outside_steps": int(outside.sum()),
        "torque_command_outside_fraction": float(outside.sum() / K),
        "torque_command_max_excess_Nm": float(beyond.max()) if len(beyond) else 0.0,
        "torque_command_Nm": {"min": float(cmd.min()), "max": float(cmd.max())} if len(cmd) else None,
        "torque_saturated_steps": int(np.any(np.abs(applied - cmd) > 1e-9, axis=1).sum()),
    }


def write_summary(path: str | Path, summary: Mapping[str, Any]) -> None:
    """Write ``summary.json`` (pretty-printed, NaN written as null)."""

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    Path(path).write_text(json.dumps(clean(dict(summary)), indent=2) + "\n")
