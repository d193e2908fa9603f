"""The run summary (``summary.json``): the figures of a run from its log arrays.

:func:`summarize` is what ``summary.json`` holds (``docs/formats.md`` lists
its keys); :func:`write_summary` writes it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..motor_model import constant_thrust_rate_bounds
from .log import BODY_COLUMNS

__all__ = ["model_acceleration", "summarize", "write_summary"]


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
    x = np.vstack([np.column_stack([log[c] for c in BODY_COLUMNS]).T, np.vstack([log[f"f{i + 1}"] for i in range(n)])])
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
    scenario_name : str
        Recorded as ``scenario``.
    seed : int
        Recorded as ``int(seed)``.
    perception : bool
        Whether the run had the perception constraint and cost, recorded as ``bool(perception)``.
    status : str
        Recorded as it is: ``"completed"``, ``"interrupted"`` or ``"failed: <error>"``.
    wall_time_s : float
        Wall time of the run, s (for the real-time factor).
    reference_offset : (3,), optional
        For ``follow_feature`` and ``follow_centroid``: the offset, to report
        the RMS against the *true* feature (or centroid) as well.
    reference_features : sequence of int, optional
        The 0-based features whose centroid the reference follows (one for
        ``follow_feature``, all for ``follow_centroid``); default ``[0]``.
    settle_s : float, optional
        The "after the first ... s" figures start here, s.
    extra : mapping, optional
        Further JSON-serialisable entries, merged in last (they replace computed keys of the same name).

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
        for name, unit, v, lo, hi in (("thrust", "N", f, g_lo, g_hi), ("torque", "Nm", tau, t_lo, t_hi)):
            use = (v - lo) / (hi - lo)  # 0 at the lower bound, 1 at the upper
            out[f"{name}_{unit}"] = {
                "min": float(v.min()),
                "max": float(v.max()),
                "bound_min": float(lo.min()),
                "bound_max": float(hi.max()),
            }
            out[f"{name}_peak_use"] = float(use.max())
            out[f"{name}_low_use"] = float(use.min())
            out[f"{name}_within_limits"] = bool(np.all(v >= lo - tol) and np.all(v <= hi + tol))
        u_use = (u - u_lo) / (u_hi - u_lo)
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
    """Write ``summary.json`` (pretty-printed, NaN and infinities written as null).

    Parameters
    ----------
    path : str or Path
        The file, overwritten; its folder must exist.
    summary : mapping
        JSON-serialisable values (:func:`summarize`); NumPy scalars are converted, and NaN and
        infinities in floats, lists, tuples and dicts are written as null.
    """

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
