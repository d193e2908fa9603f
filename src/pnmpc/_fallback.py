"""What a step applies when the solver gives no usable plan: the shifted previous plan, then a safe hover.

The step never raises on a solver hiccup.  After a failure, the plan of the
last successful step, shifted to the current time, is applied; after
``max_consecutive_failures`` failures in a row (or with no plan at all) a
hover command takes over until the solver succeeds again.  Both go through
the same motor model as the C step's commands
(:func:`pnmpc.motor_model.motor_command_function`), so the torque stays inside the
motor's range and ``gamma_dot`` is what that torque gives.
"""

from __future__ import annotations

import time

import numpy as np

from ._results import Failure, SolverStatus, StepResult
from .model import StateLayout
from .motor_model import motor_command_function
from .options import InputVariable
from .platform import Platform

__all__ = ["HOVER_RECOVERY_TIME_S", "FallbackPolicy"]

# Time constant of the safe hover command that steers the forces to hover.
HOVER_RECOVERY_TIME_S = 0.05


class FallbackPolicy:
    """The fallback command and the failure history of one controller.

    Parameters
    ----------
    platform : Platform
    layout : StateLayout
    horizon_steps : int
        ``N``.
    input_variable : InputVariable
        The plan's decision variable.
    u_bounds : tuple of ndarray (n,)
        The box on it.
    control_period_s : float
    shift_nodes : float
        Warm-start shift per control period, in shooting nodes (0: no shift).
    max_consecutive_failures : int
        ``K``: after this many failures in a row, the hover command.

    Attributes
    ----------
    consecutive_failures : int
    last_plan_u : ndarray (N, n) or None
        The plan of the last successful step.
    steps_since_plan : int
    failure_counts : dict of Failure -> int
    """

    def __init__(
        self,
        platform: Platform,
        layout: StateLayout,
        horizon_steps: int,
        input_variable: InputVariable,
        u_bounds: tuple[np.ndarray, np.ndarray],
        control_period_s: float,
        shift_nodes: float,
        max_consecutive_failures: int,
    ):
        self.platform = platform
        self.layout = layout
        self.N = horizon_steps
        self.input_variable = input_variable
        self.shift_nodes = shift_nodes
        self.max_consecutive_failures = max_consecutive_failures
        self.gamma_bounds = platform.thrust_bounds
        self.hover_gamma = platform.hover_thrusts()
        self._motor_command = motor_command_function(platform, input_variable, u_bounds, control_period_s)
        self._motor_command_from_torque = motor_command_function(
            platform, InputVariable.MOTOR_TORQUE, platform.torque_bounds, control_period_s
        )
        self.failure_counts: dict[Failure, int] = {f: 0 for f in Failure if f is not Failure.NONE}
        self.reset()

    def reset(self) -> None:
        """Forget the plan and the failure history (not the counts)."""
        self.last_plan_u: np.ndarray | None = None
        self.consecutive_failures = 0
        self.steps_since_plan = 0

    def command(
        self, x0: np.ndarray, failure: Failure, t0: float, solve_ms: float = 0.0, qp_iterations: int = 0
    ) -> StepResult:
        """The StepResult of a failed step at the state ``x0`` (``t0``: the step's start, perf_counter s)."""
        self.consecutive_failures += 1
        self.failure_counts[failure] += 1
        L = self.layout
        gamma = x0[L.gamma] if np.isfinite(x0[L.gamma]).all() else self.hover_gamma
        self.steps_since_plan += 1
        # the plan's interval that contains the current time
        shift = int(self.steps_since_plan * self.shift_nodes + 1e-9)
        plan = self.last_plan_u
        if plan is not None and self.consecutive_failures <= self.max_consecutive_failures and shift < self.N:
            status = SolverStatus.FALLBACK_SHIFTED_PLAN
            motor = self._motor_command
            u = plan[shift]
            predicted_input = np.vstack([plan[shift:], np.repeat(plan[-1:], shift, axis=0)])
        else:
            status = SolverStatus.FALLBACK_HOVER
            motor = self._motor_command_from_torque
            u = self.hover_torque(gamma)
            predicted_input = None
        gamma_dot, gamma_next, w, tau, excess = (np.asarray(v).ravel() for v in motor(gamma, u))
        if predicted_input is None:  # hold the hover command, in the decision variable's units
            first = tau if self.input_variable is InputVariable.MOTOR_TORQUE else gamma_dot
            predicted_input = np.repeat(first[None, :], self.N, axis=0)
            excess = np.zeros(1)  # the hover law saturates on purpose: no plan left the range
        return StepResult(
            gamma_dot, gamma_next, tau, w, np.repeat(np.nan_to_num(x0)[None, :], self.N + 1, axis=0),
            predicted_input, status, failure, qp_iterations, solve_ms, 0.0, 1e3 * (time.perf_counter() - t0), 0.0,
            self.consecutive_failures, float(excess[0]),
        )  # fmt: skip

    def hover_torque(self, gamma: np.ndarray) -> np.ndarray:
        """Motor torques that steer the rotor speeds to hover in about ``HOVER_RECOVERY_TIME_S``, N m.

        ``tau = c_tau w_h^2 + J_r (w_h - w) / T``: the torque that holds the
        hover speed plus a proportional term, finite from stopped rotors
        (the motor-command function then clamps it into the motor's range).
        """
        p = self.platform
        w = p.speed_from_thrust(np.clip(gamma, *self.gamma_bounds))
        w_hover = p.speed_from_thrust(self.hover_gamma)
        return p.drag_coefficients * w_hover**2 + p.rotor_inertias * (w_hover - w) / HOVER_RECOVERY_TIME_S
