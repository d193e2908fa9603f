"""One ``log.csv`` row per control step, filled from the loop's objects (:func:`pnmpc.sim.simulate`).

The column positions are looked up once per run; adjacent columns are filled
through one slice.
"""

from __future__ import annotations

import numpy as np

from .log import LogColumns, RunLog

__all__ = ["StepLog"]


def _columns_at(ix: dict[str, int], names) -> slice | list[int]:
    """Where the columns ``names`` sit in a numeric row: a slice when adjacent (cheaper to fill), else the indices."""
    idx = [ix[c] for c in names]
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return idx


class StepLog:
    """Fills one ``log.csv`` row per control step (column positions looked up once)."""

    def __init__(self, log: RunLog, columns: LogColumns, true_platform, P: int):
        n = true_platform.n_rotors
        ix = columns.index
        sl = lambda names: _columns_at(ix, names)  # noqa: E731
        # the plant's own c_f: under a thrust-coefficient mismatch the speeds are sqrt(f / true c_f)
        self.log, self.P, self.c_f = log, P, true_platform.thrust_coefficients
        self.i_t = ix["t"]
        self.i_body = sl(["px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz"])
        self.i_f, self.i_u = sl(columns.group("f", n)), sl(columns.group("u", n))
        self.i_tau, self.i_cb = sl(columns.group("tau", n)), sl(columns.group("cb", P))
        self.i_ref, self.i_refv = sl(["ref_px", "ref_py", "ref_pz"]), sl(["ref_vx", "ref_vy", "ref_vz"])
        self.i_feat = sl([f"feat{j + 1}_{a}" for j in range(P) for a in "xyz"])
        self.i_featv = sl([f"featv{j + 1}_{a}" for j in range(P) for a in "xyz"])
        self.i_est = sl([f"est{j + 1}_{a}" for j in range(P) for a in "xyz"])
        self.i_estv = sl([f"est{j + 1}_v{a}" for j in range(P) for a in "xyz"])
        self.i_acc, self.i_age = sl(["ax", "ay", "az"]), sl(columns.group("meas_age", P))
        self.i_speed, self.i_cmd = sl(columns.group("speed", n)), sl(columns.group("tau_cmd", n))
        self.i_source = sl(columns.source)
        self.i_scalars = [
            ix[c] for c in ("tau_excess", "solve_ms", "feedback_ms", "step_ms", "qp_iter", "slack", "n_meas")
        ]

    def write(self, t, body, gamma, res, step, cb, feats, pred, ref, n_meas, ages, source_values) -> None:
        row = self.log.new_row()
        row[self.i_t] = t
        row[self.i_body] = body
        row[self.i_f] = gamma
        row[self.i_u] = res.u
        row[self.i_tau] = step.applied_torque
        if self.P:
            row[self.i_cb] = cb
            row[self.i_feat] = feats[:, 0:3].ravel()
            row[self.i_featv] = feats[:, 3:6].ravel()
            row[self.i_est] = pred[0, :, 0:3].ravel()
            row[self.i_estv] = pred[0, :, 3:6].ravel()
        row[self.i_ref] = ref[0, 0:3]
        row[self.i_refv] = ref[0, 3:6]
        row[self.i_acc] = step.acceleration_start
        row[self.i_speed] = np.sqrt(gamma / self.c_f)
        row[self.i_cmd] = res.motor_torque
        row[self.i_scalars] = (
            res.torque_excess,
            res.solve_time_ms,
            res.feedback_time_ms,
            res.step_time_ms,
            res.qp_iterations,
            res.max_slack,
            n_meas,
        )
        row[self.i_age] = ages
        row[self.i_source] = source_values
        self.log.append(row, res.status.value, res.failure.value)
