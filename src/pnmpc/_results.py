"""What one control step returns: :class:`StepResult`, with its :class:`SolverStatus` and :class:`Failure`."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

__all__ = ["Failure", "SolverStatus", "StepResult"]


class SolverStatus(enum.Enum):
    """Outcome of one step."""

    SUCCESS = "success"  # the solver's plan is applied
    MAX_ITERATIONS = "max_iterations"  # SQP stopped at its iteration limit; its plan is applied
    FALLBACK_SHIFTED_PLAN = "fallback_shifted_plan"  # solver failed; previous plan, shifted
    FALLBACK_HOVER = "fallback_hover"  # K failures in a row (or no plan yet): safe hover command


class Failure(enum.Enum):
    """Why a step fell back."""

    NONE = "none"
    QP_FAILURE = "qp_failure"
    # RTI: the QP stopped at qp_solver_iter_max, which acados counts a success.  Such
    # plans were garbage where it happened (tilts of 90-170 deg in later nodes of
    # three-markers): the step falls back like after a QP failure.
    QP_ITERATION_LIMIT = "qp_iteration_limit"
    NAN = "nan"
    STATE_OUT_OF_RANGE = "state_out_of_range"
    SOLVER_ERROR = "solver_error"


@dataclass(eq=False, slots=True)
class StepResult:
    """What one control step returns.

    A plain record (not frozen: a frozen dataclass costs about 2 us more to
    build, a measurable share of a step).  Its arrays are the caller's own.

    Attributes
    ----------
    u : ndarray (n,)
        ``gamma_dot`` that ``motor_torque`` gives at the current forces, N/s.
    gamma_command : ndarray (n,)
        Propeller forces at the end of the control period, N.
    motor_torque : ndarray (n,)
        The motor torques to apply over the control period, N m: always
        finite and inside ``[torque_min, torque_max]``.
    rotor_speed : ndarray (n,)
        Rotor speeds at the current forces, rad/s.
    predicted_x : ndarray (N+1, 12+n+P)
    predicted_input : ndarray (N, n)
        The plan of the decision variable (:attr:`NMPC.input_variable`):
        motor torques in N m, or thrust rates ``gamma_dot`` in N/s.
    status : SolverStatus
    failure : Failure
        Why the step fell back (``Failure.NONE`` on success).
    qp_iterations : int
    solve_time_ms : float
        acados time of the step (preparation + feedback), ms.
    feedback_time_ms : float
        acados time of the feedback phase alone (QP with the new x0), ms.
    step_time_ms : float
        Wall time of the whole ``step()`` call, Python included, ms.
    max_slack : float
        Largest slack of the soft FoV constraint over the horizon.
    consecutive_failures : int
    torque_excess : float
        How far the plan's own first torque lay outside the motor's range
        before the guard clamped it, N m (0: the plan respected the motor).
        Only ``InputBounds.CONSTANT`` plans leave the range by more than the
        QP tolerance.
    """

    u: np.ndarray
    gamma_command: np.ndarray
    motor_torque: np.ndarray
    rotor_speed: np.ndarray
    predicted_x: np.ndarray
    predicted_input: np.ndarray
    status: SolverStatus
    failure: Failure
    qp_iterations: int
    solve_time_ms: float
    feedback_time_ms: float
    step_time_ms: float
    max_slack: float
    consecutive_failures: int
    torque_excess: float

    @property
    def ok(self) -> bool:
        return self.failure is Failure.NONE
