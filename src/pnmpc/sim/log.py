"""The run log (``log.csv``) and its reader; the run summary is :mod:`pnmpc.sim.summary`.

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
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .._yaml_io import read_text_file
from ..errors import LogFormatError

__all__ = ["BODY_COLUMNS", "LogColumns", "LogWriter", "RunLog", "read_log"]

#: Rows per block of :class:`RunLog`'s in-memory buffer (it grows one block at a time).
LOG_CHUNK_ROWS = 4096
#: Largest ``log.csv`` that :func:`read_log` reads, in bytes (about 200 000 rows of a quadrotor run).
MAX_LOG_BYTES = 256 << 20
#: Longest line of ``log.csv`` that :func:`read_log` accepts, in bytes.
MAX_LOG_LINE_BYTES = 1 << 20

STATUS_COLUMN = "status"
_TEXT_COLUMNS = ("status", "fallback")
#: The rigid-body state columns, in the state order.
BODY_COLUMNS = ("px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz")


@dataclass(frozen=True)
class LogColumns:
    """Column names of ``log.csv`` for ``n`` rotors and ``P`` features.

    Attributes
    ----------
    n_rotors : int
        n: the number of ``f``, ``u``, ``tau``, ``speed`` and ``tau_cmd`` columns.
    n_features : int
        P: the number of ``cb``, ``feat``, ``est``, ``featv`` and ``meas_age`` columns (``feat``, ``est``,
        ``featv``: three per feature and quantity).
    source : tuple of str
        The feature source's own columns (:attr:`pnmpc.sim.parts.FeatureSource.log_columns`, e.g. the
        rendered camera's per-frame detection record), appended last; empty by default.
    """

    n_rotors: int
    n_features: int
    source: tuple[str, ...] = ()

    @cached_property
    def core(self) -> tuple[str, ...]:
        """The ``docs/formats.md`` columns, in order (``status`` last)."""
        n, P = self.n_rotors, self.n_features
        cols = ["t", *BODY_COLUMNS]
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
        """E.g. ``group("f", 4)`` -> ``["f1", "f2", "f3", "f4"]``.

        Parameters
        ----------
        prefix : str
            Text before the 1-based index.
        count : int
            Number of names; none when ``count <= 0``.
        suffix : str, optional
            Text after the index, e.g. ``"_x"``.
        """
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
        """Store one row and write it to the file (if any).

        Parameters
        ----------
        numeric : ndarray, shape (len(columns.numeric),)
            The numeric columns in :attr:`LogColumns.numeric` order (e.g. from :meth:`new_row`).
        status : str
            The ``status`` column.
        fallback : str
            The ``fallback`` column: why the step fell back, ``"none"`` when it did not.
        """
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

    Text columns (``status``, ``fallback``) come back as str arrays, the numeric
    ones as float.  A row with another number of fields than the header (a
    last line cut short by a crash) is skipped.  The file must be a regular
    file of at most :data:`MAX_LOG_BYTES` bytes of UTF-8 text, with lines of at
    most :data:`MAX_LOG_LINE_BYTES` characters.

    Parameters
    ----------
    path : str or Path
        The ``log.csv`` file.

    Returns
    -------
    dict of str -> ndarray
        One array per header column, one entry per row that has as many fields as the header (other
        rows are skipped); a column holding a value that is not a number comes back as str.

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
