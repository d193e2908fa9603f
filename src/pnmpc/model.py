"""The one symbolic model of a generic multirotor (the paper's Sec. II).

Everything that evaluates the dynamics -- the controller, the plant's rigid
body, the tests and :func:`state_derivative` -- goes through the CasADi SX
expressions built here:

* body:        ``p_dot = v``, ``eta_dot = T(eta) omega`` (eq. 5),
               ``v_dot``, ``omega_dot`` from the allocation matrix (eq. 6);
* actuators:   ``gamma_dot = u`` (eq. 4) when the decision variable is the
               thrust rate, or ``gamma_dot = 2 c_f w (tau - c_tau w^2) / J_r``
               when it is the motor torque itself (:class:`InputVariable`);
* perception:  ``c_beta_j_dot`` from the feature's position and velocity
               (augmented state of eq. 13, derivative in ``docs/formats.md``).

The features' world positions and velocities ``[M_j, M_j_dot]`` enter as
parameters (P x 6, flattened row-major).  Within one shooting interval the
discretisation (:func:`rk4_step`) moves each feature at its constant
velocity, ``M_j(t_k + tau) = M_j + tau M_j_dot``, so the position the
integrator sees and the velocity that ``c_beta_dot`` uses agree.  This costs
no extra states, unlike carrying ``M_j`` as states with ``M_dot = M_j_dot``,
which gives the same trajectory.  The controller's default discretisation
(:func:`discrete_step`) integrates the perception states exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .motor_model import (
    SPEED_FLOOR_FRACTION,
    constant_thrust_rate_bounds,
    holding_torque,
    motor_command_function,
    motor_torque_values,
    rotor_speed,
    thrust_rate_bounds,
    thrust_rate_from_torque,
    thrust_rate_values,
    torque_from_thrust_rate,
)
from .options import InputVariable
from .platform import Platform
from .weights import c_beta_weight, c_beta_weight_levels, c_beta_weight_of_levels, c_beta_weight_values

__all__ = [
    "FEATURE_DIM",
    "REFERENCE_DIM",
    "SPEED_FLOOR_FRACTION",
    "InputVariable",
    "OutputLayout",
    "StateLayout",
    "SymbolicModel",
    "build_model",
    "c_beta_weight",
    "c_beta_weight_levels",
    "c_beta_weight_of_levels",
    "c_beta_weight_values",
    "constant_thrust_rate_bounds",
    "discrete_step",
    "holding_torque",
    "motor_command_function",
    "motor_torque_values",
    "perception_cosines",
    "rk4_step",
    "rotor_speed",
    "state_derivative",
    "thrust_rate_bounds",
    "thrust_rate_from_torque",
    "thrust_rate_values",
    "torque_from_thrust_rate",
]

FEATURE_DIM = 6  # [M (3), M_dot (3)] per feature, m and m/s, world frame
REFERENCE_DIM = 18  # [p, v, eta, omega, acc, omega_dot] per shooting node


def _block(start: int, size: int) -> slice:
    return slice(start, start + size)


@dataclass(frozen=True)
class StateLayout:
    """Named index ranges of ``x = [p, v, eta, omega, gamma, c_beta]``.

    Attributes
    ----------
    n_rotors : int
        ``n``: the length of ``gamma`` and of ``u`` (``Platform.n_rotors``).
    n_features : int
        ``P``: the length of ``c_beta``, one per feature; 0 for a state without perception.
    """

    n_rotors: int
    n_features: int

    p = _block(0, 3)  # m, world
    v = _block(3, 3)  # m/s, world
    eta = _block(6, 3)  # rad, [roll, pitch, yaw] ZYX
    omega = _block(9, 3)  # rad/s, body
    body = _block(0, 12)

    @property
    def gamma(self) -> slice:
        """Propeller forces, N."""
        return _block(12, self.n_rotors)

    @property
    def c_beta(self) -> slice:
        """Perception states (cosines), dimensionless."""
        return _block(12 + self.n_rotors, self.n_features)

    @property
    def nx(self) -> int:
        """State dimension ``12 + n + P``."""
        return 12 + self.n_rotors + self.n_features

    @property
    def nu(self) -> int:
        """Input dimension ``n`` (``u = gamma_dot``, N/s)."""
        return self.n_rotors


@dataclass(frozen=True)
class OutputLayout:
    """Named index ranges of ``y = h(x, u)`` (eq. 15)."""

    n_features: int

    p = _block(0, 3)
    v = _block(3, 3)
    eta = _block(6, 3)
    omega = _block(9, 3)
    acc = _block(12, 3)  # m/s^2, world
    omega_dot = _block(15, 3)  # rad/s^2, body
    reference = _block(0, REFERENCE_DIM)

    @property
    def c_beta(self) -> slice:
        return _block(REFERENCE_DIM, self.n_features)

    @property
    def ny(self) -> int:
        return REFERENCE_DIM + self.n_features


# --------------------------------------------------------------------------- kinematics


def rotation_wb(eta: ca.SX) -> ca.SX:
    """``R_WB = Rz(psi) Ry(theta) Rx(phi)`` as a CasADi expression (3 x 3)."""
    cr, sr = ca.cos(eta[0]), ca.sin(eta[0])
    cp, sp = ca.cos(eta[1]), ca.sin(eta[1])
    cy, sy = ca.cos(eta[2]), ca.sin(eta[2])
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )


def euler_rate_matrix(eta: ca.SX) -> ca.SX:
    """``T(eta)`` with ``eta_dot = T(eta) omega`` (singular at pitch = +-90 deg)."""
    cr, sr = ca.cos(eta[0]), ca.sin(eta[0])
    cp, tp = ca.cos(eta[1]), ca.tan(eta[1])
    return ca.vertcat(
        ca.horzcat(1, sr * tp, cr * tp),
        ca.horzcat(0, cr, -sr),
        ca.horzcat(0, sr / cp, cr / cp),
    )


def perception_cosines(platform: Platform, p: ca.SX, R_WB: ca.SX, positions: list) -> list:
    """``c_beta_j`` of every feature from the pose (algebraic form).

    Parameters
    ----------
    platform : Platform
    p : SX (3,)
        Body position in W, m.
    R_WB : SX (3, 3)
    positions : list of SX (3,)
        Feature positions ``M_j`` in W, m.
    """
    s = platform.sensor
    origin = p + ca.mtimes(R_WB, ca.DM(s.position))
    axis_w = ca.mtimes(R_WB, ca.DM(s.optical_axis))
    out = []
    for M in positions:
        d = M - origin
        out.append(ca.dot(axis_w, d) / ca.norm_2(d))
    return out


# --------------------------------------------------------------------------- the model


@dataclass(frozen=True)
class SymbolicModel:
    """Symbols and expressions of one platform with ``P`` features.

    Attributes
    ----------
    x : SX (nx,)
    u : SX (n,)
    features : SX (6P,)
        ``[M_1, M_1_dot, M_2, ...]``, world frame.
    x_dot : SX (nx,)
        ``f(x, u, features)``.
    y : SX (18 + P,)
        Output ``h(x, u)`` of eq. 15 (``c_beta`` from the augmented state).
    c_beta_algebraic : SX (P,)
        ``c_beta`` computed from the pose in ``x`` and the feature positions,
        used to (re)initialise the augmented state.
    input_variable : InputVariable
        What ``u`` is: the motor torques (N m) or the thrust rates (N/s).
    gamma_dot : SX (n,)
        The thrust rates ``f(x, u)`` gives the forces (``u`` itself for
        ``InputVariable.THRUST_RATE``).
    """

    platform: Platform
    layout: StateLayout
    outputs: OutputLayout
    x: ca.SX
    u: ca.SX
    features: ca.SX
    x_dot: ca.SX
    y: ca.SX
    c_beta_algebraic: ca.SX
    input_variable: InputVariable
    gamma_dot: ca.SX

    @property
    def n_features(self) -> int:
        return self.layout.n_features

    def function(self, name: str, outputs: list) -> ca.Function:
        """A CasADi function of ``(x, u, features)``."""
        return ca.Function(name, [self.x, self.u, self.features], outputs, ["x", "u", "features"], [name])

    def feature_positions(self, features: ca.SX) -> list:
        return [features[FEATURE_DIM * j : FEATURE_DIM * j + 3] for j in range(self.n_features)]


def _dynamics(
    platform: Platform, layout: StateLayout, x: ca.SX, u: ca.SX, features: ca.SX, input_variable: InputVariable
):
    """Return ``(x_dot, acc, omega_dot, gamma_dot)`` as SX expressions."""
    G = platform.allocation_matrix()
    J = platform.inertia
    p, v, eta, omega = x[layout.p], x[layout.v], x[layout.eta], x[layout.omega]
    gamma = x[layout.gamma]  # c_beta's own dynamics do not depend on c_beta

    R = rotation_wb(eta)
    force_b = ca.mtimes(ca.DM(G[0:3]), gamma)
    moment_b = ca.mtimes(ca.DM(G[3:6]), gamma)
    acc = ca.mtimes(R, force_b) / platform.mass - ca.DM([0.0, 0.0, platform.gravity])
    omega_dot = ca.mtimes(ca.DM(np.linalg.inv(J)), moment_b - ca.cross(omega, ca.mtimes(ca.DM(J), omega)))
    eta_dot = ca.mtimes(euler_rate_matrix(eta), omega)

    s = platform.sensor
    r_s, z_s = ca.DM(s.position), ca.DM(s.optical_axis)
    origin = p + ca.mtimes(R, r_s)
    axis_w = ca.mtimes(R, z_s)
    axis_w_dot = ca.mtimes(R, ca.cross(omega, z_s))
    origin_dot = v + ca.mtimes(R, ca.cross(omega, r_s))
    c_beta_dot = []
    for j in range(layout.n_features):
        M = features[FEATURE_DIM * j : FEATURE_DIM * j + 3]
        M_dot = features[FEATURE_DIM * j + 3 : FEATURE_DIM * (j + 1)]
        d = M - origin
        d_dot = M_dot - origin_dot
        inv_norm = 1.0 / ca.norm_2(d)
        bearing = d * inv_norm
        bearing_dot = d_dot * inv_norm - d * (ca.dot(d, d_dot) * inv_norm**3)
        c_beta_dot.append(ca.dot(axis_w_dot, bearing) + ca.dot(axis_w, bearing_dot))

    if input_variable is InputVariable.MOTOR_TORQUE:
        gamma_dot = thrust_rate_from_torque(platform, gamma, u)
    else:
        gamma_dot = u
    x_dot = ca.vertcat(v, acc, eta_dot, omega_dot, gamma_dot, *c_beta_dot)
    return x_dot, acc, omega_dot, gamma_dot


def build_model(
    platform: Platform, n_features: int, input_variable: InputVariable = InputVariable.THRUST_RATE
) -> SymbolicModel:
    """Build the symbolic model ``x_dot = f(x, u, features)`` and ``y = h(x, u)``.

    Parameters
    ----------
    platform : Platform
    n_features : int
        Number ``P >= 0`` of perception features.
    input_variable : InputVariable
        What ``u`` is; the paper's ``u = gamma_dot`` by default.
    """
    layout = StateLayout(platform.n_rotors, n_features)
    outputs = OutputLayout(n_features)
    x = ca.SX.sym("x", layout.nx)
    u = ca.SX.sym("u", layout.nu)
    features = ca.SX.sym("features", FEATURE_DIM * n_features)
    x_dot, acc, omega_dot, gamma_dot = _dynamics(platform, layout, x, u, features, input_variable)
    y = ca.vertcat(x[layout.p], x[layout.v], x[layout.eta], x[layout.omega], acc, omega_dot, x[layout.c_beta])
    R = rotation_wb(x[layout.eta])
    positions = [features[FEATURE_DIM * j : FEATURE_DIM * j + 3] for j in range(n_features)]
    cb = perception_cosines(platform, x[layout.p], R, positions)
    c_beta_algebraic = ca.vertcat(*cb) if cb else ca.SX(0, 1)
    return SymbolicModel(
        platform=platform,
        layout=layout,
        outputs=outputs,
        x=x,
        u=u,
        features=features,
        x_dot=x_dot,
        y=y,
        c_beta_algebraic=c_beta_algebraic,
        input_variable=input_variable,
        gamma_dot=gamma_dot,
    )


def _advance_features(features: ca.SX, n_features: int, tau: float) -> ca.SX:
    """Features after ``tau`` seconds at constant velocity."""
    if n_features == 0:
        return features
    parts = []
    for j in range(n_features):
        M = features[FEATURE_DIM * j : FEATURE_DIM * j + 3]
        M_dot = features[FEATURE_DIM * j + 3 : FEATURE_DIM * (j + 1)]
        parts += [M + tau * M_dot, M_dot]
    return ca.vertcat(*parts)


def discrete_step(model: SymbolicModel, dt: float, steps: int = 1) -> ca.SX:
    """One shooting interval as SX: RK4 for body and actuators, exact for ``c_beta``.

    ``steps`` RK4 sub-steps (see :func:`rk4_substeps`).

    ``c_beta_j_dot`` is the time derivative of the algebraic ``c_beta_j``
    (pose and feature), so its integral over the interval is a difference:
    ``c_beta_{k+1} = c_beta_k + cb(x_{k+1}, M(t_k + dt)) - cb(x_k, M(t_k))``.
    This keeps the augmented state of eq. 13 consistent with the pose it
    predicts, and its Jacobian costs half as much as four RK4 stages of the
    perception dynamics.
    """
    x_next = rk4_step(model, dt, steps)
    if model.n_features == 0:
        return x_next
    layout = model.layout
    cb = model.function("c_beta", [model.c_beta_algebraic])
    moved = _advance_features(model.features, model.n_features, dt)
    c_beta_next = model.x[layout.c_beta] + cb(x_next, model.u, moved) - cb(model.x, model.u, model.features)
    return ca.vertcat(x_next[: layout.c_beta.start], c_beta_next)


def rk4_substeps(platform: Platform, dt: float, input_variable: InputVariable) -> int:
    """RK4 sub-steps per shooting interval: none beyond one unless the motor model is stiff.

    With the motor torque as the input, the rotor dynamics are in the model; a
    sub-step no longer than the fastest rotor time constant
    (:meth:`Platform.motor_time_constants` at the top thrust) keeps RK4
    accurate (2 % per step at ``h = tau``) and far from its stability limit
    (``h = 2.8 tau``).  A tilted hexarotor with light rotors (time constant
    0.013 s) flipped in the ``flight`` scenario with one 0.05 s step.  The
    thrust rate as the input has no such pole.
    """
    if input_variable is InputVariable.THRUST_RATE:
        return 1
    fastest = float(np.min(platform.motor_time_constants(platform.thrust_bounds[1])))
    return max(1, math.ceil(dt / fastest - 1e-9))


def rk4_step(model: SymbolicModel, dt: float, steps: int = 1) -> ca.SX:
    """Classic explicit RK4 over ``dt`` seconds (``steps`` sub-steps), as SX.

    The same four-stage scheme as acados ERK with ``num_stages = 4``; the
    features move at constant velocity inside the interval.
    """
    f = model.function("f", [model.x_dot])
    x = model.x
    h = dt / steps
    for k in range(steps):
        t0 = k * h

        def feat(tau, t0=t0):
            return _advance_features(model.features, model.n_features, t0 + tau)

        k1 = f(x, model.u, feat(0.0))
        k2 = f(x + 0.5 * h * k1, model.u, feat(0.5 * h))
        k3 = f(x + 0.5 * h * k2, model.u, feat(0.5 * h))
        k4 = f(x + h * k3, model.u, feat(h))
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# --------------------------------------------------------------------------- numeric


@lru_cache(maxsize=32)
def _numeric_functions(
    platform: Platform, n_features: int, input_variable: InputVariable = InputVariable.THRUST_RATE
) -> tuple[ca.Function, ca.Function, ca.Function]:
    model = build_model(platform, n_features, input_variable)
    return (
        model.function("f", [model.x_dot]),
        model.function("h", [model.y]),
        model.function("c_beta", [model.c_beta_algebraic]),
    )


def _check_features(features, n_features_hint: int | None = None) -> np.ndarray:
    feats = np.asarray(features, dtype=float)
    if feats.size == 0:
        return np.zeros((0, FEATURE_DIM))
    if feats.ndim == 1 and feats.size % FEATURE_DIM == 0:
        feats = feats.reshape(-1, FEATURE_DIM)
    if feats.ndim != 2 or feats.shape[1] != FEATURE_DIM:
        raise ValueError(f"features must have shape (P, 6) of [M, M_dot], got {np.shape(features)}")
    return feats


def state_derivative(platform: Platform, x, u, features) -> np.ndarray:
    """Evaluate ``x_dot = f(x, u, features)`` numerically.

    Parameters
    ----------
    platform : Platform
    x : array_like, shape (12 + n + P,)
    u : array_like, shape (n,)
        ``gamma_dot``, N/s.
    features : array_like, shape (P, 6)
        ``[M_j, M_j_dot]`` in W.

    Returns
    -------
    numpy.ndarray, shape (12 + n + P,)
    """
    feats = _check_features(features)
    n_features = feats.shape[0]
    x = np.asarray(x, dtype=float).ravel()
    u = np.asarray(u, dtype=float).ravel()
    nx = 12 + platform.n_rotors + n_features
    if x.shape != (nx,):
        raise ValueError(f"x must have shape ({nx},) = 12 + n + P, got {x.shape}")
    if u.shape != (platform.n_rotors,):
        raise ValueError(f"u must have shape ({platform.n_rotors},), got {u.shape}")
    f, _, _ = _numeric_functions(platform, n_features)
    return np.asarray(f(x, u, feats.ravel())).ravel()


def output_map(platform: Platform, x, u, features) -> np.ndarray:
    """Evaluate the output ``y = h(x, u)`` of eq. 15 (here a function of ``x`` alone), shape (18 + P,).

    Parameters
    ----------
    platform : Platform
    x : array_like, shape (12 + n + P,)
        State; ``y`` takes its ``c_beta`` from the augmented state, not from the pose.
    u : array_like, shape (n,)
        ``gamma_dot``, N/s (``y`` does not depend on it: ``acc`` and ``omega_dot`` come from ``gamma``).
    features : array_like, shape (P, 6)
        ``[M_j, M_j_dot]`` in W; only its row count ``P`` matters here.
    """
    feats = _check_features(features)
    _, h, _ = _numeric_functions(platform, feats.shape[0])
    return np.asarray(h(np.asarray(x, float), np.asarray(u, float), feats.ravel())).ravel()


def c_beta_from_pose(platform: Platform, x, features) -> np.ndarray:
    """``c_beta`` of each feature from the pose in ``x`` (algebraic), shape (P,).

    Parameters
    ----------
    platform : Platform
    x : array_like, shape (12 + n + P,)
        State; only ``p`` (m) and ``eta`` (rad) are used.
    features : array_like, shape (P, 6)
        ``[M_j, M_j_dot]`` in W (m, m/s); only the positions ``M_j`` are used.
    """
    feats = _check_features(features)
    _, _, cb = _numeric_functions(platform, feats.shape[0])
    x = np.asarray(x, float)
    return np.asarray(cb(x, np.zeros(platform.n_rotors), feats.ravel())).ravel()
