"""The motor model (the paper's eqs. 8-9): rotor speed, torque and thrust rate of each rotor.

``J_r w_dot = tau - c_tau w^2`` with ``gamma = c_f w^2``, so a motor torque
``tau`` gives the thrust rate ``gamma_dot = 2 c_f w (tau - c_tau w^2) / J_r``
and back.  Symbolic (CasADi SX/DM) where the OCP and the C step use it, with
numeric wrappers on arrays; :func:`motor_command_function` is what turns the
plan's first input into the commands that leave the controller.  Part of the
one model (:mod:`pnmpc.model` re-exports these names).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .options import InputVariable
from .platform import Platform

__all__ = [
    "SPEED_FLOOR_FRACTION",
    "constant_thrust_rate_bounds",
    "holding_torque",
    "motor_command_function",
    "motor_torque_values",
    "rotor_speed",
    "thrust_rate_bounds",
    "thrust_rate_from_torque",
    "thrust_rate_values",
    "torque_from_thrust_rate",
]

# Below this fraction of speed_max the motor model is evaluated at the floor
# speed: gamma = c_f w^2 is a poor coordinate at w = 0 (d w / d gamma is
# infinite there), and a thrust rate at w = 0 would need an infinite torque.
SPEED_FLOOR_FRACTION = 0.02


def rotor_speed(platform: Platform, gamma):
    """``w = sqrt(gamma / c_f)`` (rad/s), evaluated no lower than the floor speed.

    The floor (``SPEED_FLOOR_FRACTION * speed_max``) lies below every
    ``speed_min`` of a sensible motor; it only keeps the motor model finite
    and differentiable for a stopped rotor.  Works on CasADi SX/DM.
    """
    c_f = ca.DM(platform.thrust_coefficients)
    floor = c_f * ca.DM(SPEED_FLOOR_FRACTION * platform.speed_bounds[1]) ** 2
    return ca.sqrt(ca.fmax(gamma, floor) / c_f)


def thrust_rate_from_torque(platform: Platform, gamma, tau):
    """``gamma_dot = 2 c_f w (tau - c_tau w^2) / J_r`` (N/s) from ``J_r w_dot = tau - c_tau w^2``."""
    c_f = ca.DM(platform.thrust_coefficients)
    c_tau = ca.DM(platform.drag_coefficients)
    J_r = ca.DM(platform.rotor_inertias)
    w = rotor_speed(platform, gamma)
    return 2.0 * c_f * w * (tau - c_tau * w**2) / J_r


def torque_from_thrust_rate(platform: Platform, gamma, gamma_dot):
    """``tau_m = J_r gamma_dot / (2 c_f w) + c_tau w^2`` (N m): the torque that realises ``gamma_dot``."""
    c_f = ca.DM(platform.thrust_coefficients)
    c_tau = ca.DM(platform.drag_coefficients)
    J_r = ca.DM(platform.rotor_inertias)
    w = rotor_speed(platform, gamma)
    return J_r * gamma_dot / (2.0 * c_f * w) + c_tau * w**2


def holding_torque(platform: Platform, gamma):
    """``c_tau w^2`` (N m): the motor torque that holds the rotor speed (``gamma_dot = 0``)."""
    return ca.DM(platform.drag_coefficients) * rotor_speed(platform, gamma) ** 2


def _clamp(v, lo, hi):
    return ca.fmin(ca.fmax(v, ca.DM(lo)), ca.DM(hi))


@lru_cache(maxsize=32)
def _motor_functions(platform: Platform) -> tuple[ca.Function, ca.Function]:
    """``(gamma, tau) -> gamma_dot`` and ``(gamma, gamma_dot) -> tau`` of one rotor set, as CasADi functions."""
    n = platform.n_rotors
    gamma, v = ca.SX.sym("gamma", n), ca.SX.sym("v", n)
    return (
        ca.Function("thrust_rate", [gamma, v], [thrust_rate_from_torque(platform, gamma, v)]),
        ca.Function("motor_torque", [gamma, v], [torque_from_thrust_rate(platform, gamma, v)]),
    )


def _rowwise(f: ca.Function, n: int, gamma, v) -> np.ndarray:
    """``f(gamma, v)`` on every row of the broadcast ``(..., n)`` arrays, shape of the broadcast."""
    g, v = np.broadcast_arrays(np.asarray(gamma, float), np.asarray(v, float))
    if g.shape[-1:] != (n,):
        raise ValueError(f"the last axis must have the {n} rotors, got shape {g.shape}")
    rows = g.reshape(-1, n)
    if rows.shape[0] == 0:
        return np.zeros(g.shape)
    out = f.map(rows.shape[0])(rows.T, v.reshape(-1, n).T)
    return np.asarray(out).T.reshape(g.shape)


def thrust_rate_values(platform: Platform, gamma, tau) -> np.ndarray:
    """:func:`thrust_rate_from_torque` on arrays: ``gamma_dot`` (N/s) from forces (N) and torques (N m).

    ``gamma`` and ``tau`` broadcast to shape ``(..., n)``; so does the result.
    """
    return _rowwise(_motor_functions(platform)[0], platform.n_rotors, gamma, tau)


def motor_torque_values(platform: Platform, gamma, gamma_dot) -> np.ndarray:
    """:func:`torque_from_thrust_rate` on arrays: motor torques (N m) from forces (N) and thrust rates (N/s)."""
    return _rowwise(_motor_functions(platform)[1], platform.n_rotors, gamma, gamma_dot)


def thrust_rate_bounds(platform: Platform, gamma) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 9's state-dependent bounds on ``gamma_dot``, N/s, each of ``gamma``'s shape ``(..., n)``.

    The thrust rates of the motor's least and greatest torque at the rotor
    speeds of the forces ``gamma``.
    """
    t_lo, t_hi = platform.torque_bounds
    return thrust_rate_values(platform, gamma, t_lo), thrust_rate_values(platform, gamma, t_hi)


def constant_thrust_rate_bounds(platform: Platform) -> tuple[np.ndarray, np.ndarray]:
    """The paper's constant bounds on ``gamma_dot`` (eq. 14f), N/s, each shape (n,).

    Eq. 9 at the hover forces: exact near hover, where the vehicle spends its
    time; away from hover ``InputBounds.MOTOR_TORQUE`` is exact.
    """
    return thrust_rate_bounds(platform, platform.hover_thrusts())


def motor_command_function(
    platform: Platform,
    input_variable: InputVariable,
    input_box: tuple[np.ndarray, np.ndarray],
    control_period_s: float,
    name: str = "motor_command",
) -> ca.Function:
    """The commands that leave the controller, from the plan's first input.

    ``(gamma (n), u0 (n)) -> (gamma_dot, gamma_next, w, tau, excess)``:
    ``gamma`` is the measured force (clamped into eq. 8's range), ``u0`` the
    plan's first decision value (clamped into ``input_box``).  The torque
    ``tau`` is always inside ``[tau_min, tau_max]``; ``gamma_dot`` is the
    rate that torque gives (so the two agree), ``gamma_next`` the force after
    one control period, ``w`` the rotor speed (0 for a stopped rotor) and
    ``excess`` (scalar, N m) how far the plan's own torque lay outside the
    motor's range before that clamp (0 when it was inside).

    The C step compiles this function (see ``csrc/pnmpc_rti.c``) and the
    controller's fallback calls it, so the motor model exists once.
    """
    n = platform.n_rotors
    gamma = ca.SX.sym("gamma", n)
    u0 = ca.SX.sym("u0", n)
    g_lo, g_hi = platform.thrust_bounds
    t_lo, t_hi = platform.torque_bounds
    g = _clamp(gamma, g_lo, g_hi)
    u = _clamp(u0, *input_box)
    if input_variable is InputVariable.MOTOR_TORQUE:
        tau_plan, tau_raw = u, u0
    else:
        tau_plan, tau_raw = torque_from_thrust_rate(platform, g, u), torque_from_thrust_rate(platform, g, u0)
    tau = _clamp(tau_plan, t_lo, t_hi)
    gamma_dot = thrust_rate_from_torque(platform, g, tau)
    gamma_next = _clamp(g + control_period_s * gamma_dot, g_lo, g_hi)
    w = ca.sqrt(g / ca.DM(platform.thrust_coefficients))
    # measured on the plan's own value, before any clamp: a check of the solver, not of the guard
    excess = ca.mmax(ca.fmax(ca.fmax(ca.DM(t_lo) - tau_raw, tau_raw - ca.DM(t_hi)), 0.0))
    return ca.Function(
        name,
        [gamma, u0],
        [gamma_dot, gamma_next, w, tau, excess],
        ["gamma", "u0"],
        ["gamma_dot", "gamma_next", "w", "tau", "excess"],
    )
