"""Motor-torque-level multirotor plant for the closed-loop simulation.

The plant is the "real" vehicle the controller flies.  Its state is the rigid
body ``[p (3), v (3), eta (3), omega (3)]`` (the first 12 entries of the
controller's state, same frames and units as ``docs/formats.md``) plus the
rotor speeds ``w`` (n, rad/s).  Its input is the motor torque ``tau_m`` (n, N m),
held constant over one control period (zero-order hold):

* rotors:      ``J_r w_dot = tau_m - c_tau w^2``, with ``tau_m`` saturated at
  ``[tau_min, tau_max]`` and ``w`` kept in ``[w_min, w_upper]``
  (:attr:`pnmpc.Platform.speed_bounds`): at a bound, a derivative that would
  leave the interval is zero (an idle/limit-speed ESC), and the speed is
  clipped after every sub-step;
* propellers:  ``gamma = c_f w^2``;
* rigid body:  the symbolic model of :mod:`pnmpc.model` (eq. 5-6) evaluated
  with those forces, plus the optional disturbances of
  :class:`PlantDisturbances`.

One CasADi function integrates a whole control period with a fixed number of
classic RK4 sub-steps (``substep_s``, 1 ms by default, so >= 1 kHz) and is
called once per control step.  The body dynamics are *the* model expressions
(:func:`pnmpc.model.build_model`), not a re-implementation.

Mismatch and disturbances (all off by default)
----------------------------------------------
* ``mass_scale``, ``inertia_scale``: the plant's true mass / inertia are the
  platform's times these factors (the controller keeps the nominal ones).
* ``thrust_coefficient_scale``, ``drag_coefficient_scale``,
  ``rotor_inertia_scale``: the same for every rotor's ``c_f``, ``c_tau`` and
  ``J_r`` (so ``kappa`` and the allocation's moments change too).
* ``linear_drag``: body-frame linear drag ``F_B = -D R_WB^T v`` (N s/m).
* ``rotor_inertia_effects``: the gyroscopic torque of the spinning rotors
  ``-omega x sum_i s_i J_r,i w_i a_i`` and the reaction to the rotor
  acceleration ``-sum_i s_i J_r,i w_dot_i a_i`` (the steady drag reaction is
  already in ``G``).
* ``gust``: a constant world-frame force over a time window.
* ``estimate_noise``: Gaussian noise on the state handed to the controller
  (:meth:`Plant.measured_state`); the plant itself is unaffected.

All randomness comes from one seeded :class:`numpy.random.Generator`, so a run
is deterministic for a given seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ScenarioError, short_repr
from ..model import StateLayout, build_model, c_beta_from_pose, rotation_wb
from ..platform import Platform
from ._buffered import BufferedFunction
from .disturbances import (  # re-exported: defined here first
    EstimateNoise,
    Gust,
    PlantDisturbances,
    _true_platform,
    checked_periods,
)

__all__ = [
    "DEFAULT_SUBSTEP_S",
    "EstimateNoise",
    "Gust",
    "Plant",
    "PlantDisturbances",
    "PlantStep",
]

DEFAULT_SUBSTEP_S = 1e-3  # s: the rigid body is integrated at >= 1 kHz


@dataclass(frozen=True)
class PlantStep:
    """What the plant reports after one control period.

    Attributes
    ----------
    t : float
        Time at the end of the period, s.
    applied_torque : ndarray (n,)
        The saturated torques actually held over the period, N m.
    saturated : ndarray of bool (n,)
        Which commands hit a torque limit.
    acceleration_start : ndarray (3,)
        World acceleration ``v_dot`` at the *start* of the period (the state
        before the step), m/s^2: the true value, disturbances included.
    """

    t: float
    applied_torque: np.ndarray
    saturated: np.ndarray
    acceleration_start: np.ndarray


def _build_period_function(
    platform: Platform, dist: PlantDisturbances, n_sub: int, h: float
) -> tuple[ca.Function, ca.Function]:
    """CasADi functions of the plant: one control period, and the right-hand side.

    ``period(s0, tau, f_ext) -> (s1, acc0)``: ``s = [body (12), w (n)]``;
    ``tau`` (n) the saturated torques; ``f_ext`` (3 x n_sub) the world-frame
    external force per sub-step; ``acc0`` the world acceleration at ``s0``.
    ``rhs(s, tau, f_ext (3)) -> s_dot``.
    """
    true = _true_platform(platform, dist)
    n = platform.n_rotors
    model = build_model(true, 0)
    layout = model.layout
    f_model = model.function("f", [model.x_dot])
    w_lo, w_hi = platform.speed_bounds
    c_f = ca.DM(true.thrust_coefficients)
    c_tau = ca.DM(true.drag_coefficients)
    J_r = ca.DM(true.rotor_inertias)
    axes = np.array([r.axis for r in platform.rotors]).T  # 3 x n
    spin_axes = ca.DM(axes * platform.spins[None, :])  # s_i a_i, 3 x n
    J_inv = ca.DM(np.linalg.inv(true.inertia))
    drag = ca.DM(np.asarray(dist.linear_drag))

    s = ca.SX.sym("s", 12 + n)
    tau = ca.SX.sym("tau", n)
    fe = ca.SX.sym("f_ext", 3)

    def rhs(state, force_w):
        body, w = state[0:12], state[12:]
        w_dot_raw = (tau - c_tau * w**2) / J_r
        at_lo = ca.logic_and(w <= ca.DM(w_lo), w_dot_raw < 0)
        at_hi = ca.logic_and(w >= ca.DM(w_hi), w_dot_raw > 0)
        w_dot = ca.if_else(ca.logic_or(at_lo, at_hi), 0, w_dot_raw)
        gamma = c_f * w**2
        x = ca.vertcat(body, gamma)
        body_dot = f_model(x, ca.SX.zeros(n), ca.SX(0, 1))[0:12]
        R = rotation_wb(body[layout.eta])
        v, omega = body[layout.v], body[layout.omega]
        extra_force_w = force_w
        if float(np.max(dist.linear_drag)) > 0.0:
            extra_force_w = extra_force_w - ca.mtimes(R, drag * ca.mtimes(R.T, v))
        extra_moment_b = ca.SX.zeros(3)
        if dist.rotor_inertia_effects:
            h_rot = ca.mtimes(spin_axes, J_r * w)  # rotor angular momentum, B
            extra_moment_b = -ca.cross(omega, h_rot) - ca.mtimes(spin_axes, J_r * w_dot)
        acc_extra = extra_force_w / true.mass
        omega_dot_extra = ca.mtimes(J_inv, extra_moment_b)
        body_dot = ca.vertcat(
            body_dot[0:3],
            body_dot[3:6] + acc_extra,
            body_dot[6:9],
            body_dot[9:12] + omega_dot_extra,
        )
        return ca.vertcat(body_dot, w_dot)

    rhs_fun = ca.Function("plant_rhs", [s, tau, fe], [rhs(s, fe)], ["s", "tau", "f_ext"], ["s_dot"])
    f_ext = ca.SX.sym("f_ext_all", 3, n_sub)
    state = s
    lo = ca.DM(np.concatenate([np.full(12, -np.inf), w_lo]))
    hi = ca.DM(np.concatenate([np.full(12, np.inf), w_hi]))
    for k in range(n_sub):
        fk = f_ext[:, k]
        k1 = rhs_fun(state, tau, fk)
        k2 = rhs_fun(state + 0.5 * h * k1, tau, fk)
        k3 = rhs_fun(state + 0.5 * h * k2, tau, fk)
        k4 = rhs_fun(state + h * k3, tau, fk)
        state = state + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        state = ca.fmin(ca.fmax(state, lo), hi)
    acc0 = rhs_fun(s, tau, f_ext[:, 0])[3:6]
    period = ca.Function("plant_period", [s, tau, f_ext], [state, acc0], ["s0", "tau", "f_ext"], ["s1", "acc0"])
    return period, rhs_fun


class Plant:
    """Simulated multirotor driven by motor torques.

    Parameters
    ----------
    platform : Platform
        The nominal platform (the one the controller uses).
    control_period_s : float
        Zero-order-hold period of the torque command, s, in [1/2000, 1/10] (``ScenarioError`` otherwise).
    substep_s : float
        Largest RK4 sub-step, s (the range of ``plant.substep_s``, default 1 ms).  The period is split
        into ``ceil(control_period_s / substep_s)`` equal sub-steps.
    disturbances : PlantDisturbances, optional
        Mismatch and disturbances; none by default.
    rng : numpy.random.Generator or int, optional
        Source of the state-estimate noise (or its seed; default seed 0).

    Attributes
    ----------
    body : ndarray (12,)
        ``[p, v, eta, omega]``, SI units.
    rotor_speeds : ndarray (n,)
        ``w``, rad/s.
    """

    def __init__(
        self,
        platform: Platform,
        control_period_s: float,
        *,
        substep_s: float = DEFAULT_SUBSTEP_S,
        disturbances: PlantDisturbances | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        control_period_s, substep_s = checked_periods("Plant", control_period_s, substep_s)
        self.platform = platform
        self.disturbances = disturbances if disturbances is not None else PlantDisturbances()
        self.control_period_s = float(control_period_s)
        self.n_substeps = max(1, math.ceil(self.control_period_s / substep_s - 1e-9))
        self.substep_s = self.control_period_s / self.n_substeps
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
        self.true_platform = _true_platform(platform, self.disturbances)
        self._fun, self._rhs = _build_period_function(platform, self.disturbances, self.n_substeps, self.substep_s)
        self._tau_lo, self._tau_hi = platform.torque_bounds
        self._w_lo, self._w_hi = platform.speed_bounds
        self._c_f = self.true_platform.thrust_coefficients
        self._c_tau = self.true_platform.drag_coefficients
        self._sub_offsets = self.substep_s * np.arange(self.n_substeps)
        self._last_torque = self._c_tau * self.true_platform.speed_from_thrust(platform.hover_thrusts()) ** 2
        self._period = BufferedFunction(self._fun)
        # The disturbances are frozen: whether the estimate is noisy is known now.
        self._noisy = self.disturbances.estimate_noise.active
        self._body_std = self.disturbances.estimate_noise.body_std
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(
        self,
        position: Sequence[float] = (0.0, 0.0, 0.0),
        *,
        velocity: Sequence[float] = (0.0, 0.0, 0.0),
        attitude: Sequence[float] = (0.0, 0.0, 0.0),
        angular_rate: Sequence[float] = (0.0, 0.0, 0.0),
        rotor_speeds: Sequence[float] | None = None,
        t: float = 0.0,
    ) -> None:
        """Set the state; the rotor speeds default to those giving the nominal hover forces.

        Parameters
        ----------
        position : (3,), m
        velocity : (3,), m/s
        attitude : (3,), rad ``[roll, pitch, yaw]``
        angular_rate : (3,), rad/s, body frame
        rotor_speeds : (n,), rad/s, optional
        t : float, s
        """
        body = np.concatenate([position, velocity, attitude, angular_rate]).astype(float)
        if body.shape != (12,):
            raise ScenarioError("position, velocity, attitude and angular_rate must have 3 values each")
        if rotor_speeds is None:
            w = self.true_platform.speed_from_thrust(self.platform.hover_thrusts())
        else:
            w = np.asarray(rotor_speeds, dtype=float)
            if w.shape != (self.platform.n_rotors,):
                raise ScenarioError(f"rotor_speeds must have shape ({self.platform.n_rotors},), got {w.shape}")
        self._s = np.concatenate([body, np.clip(w, self._w_lo, self._w_hi)])
        self._t0 = float(t)
        self._steps = 0
        self._last_torque = self._c_tau * self._s[12:] ** 2

    @property
    def t(self) -> float:
        """Plant time, s (start time plus whole control periods, no drift)."""
        return self._t0 + self._steps * self.control_period_s

    @property
    def body(self) -> np.ndarray:
        """Rigid-body state ``[p, v, eta, omega]`` (12,) (a copy)."""
        return self._s[:12].copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Rotor speeds ``w`` (n,), rad/s (a copy)."""
        return self._s[12:].copy()

    @property
    def thrusts(self) -> np.ndarray:
        """Propeller forces ``gamma = c_f w^2`` (n,), N."""
        return self._c_f * self._s[12:] ** 2

    def acceleration(self, torque: np.ndarray | None = None) -> np.ndarray:
        """World acceleration ``v_dot`` (3,) at the current state, m/s^2.

        ``torque`` (n, N m; default: the last applied one) only matters with
        the rotor-inertia effects.  Costs one extra function call: the loop
        uses :attr:`PlantStep.acceleration_start` instead.

        Parameters
        ----------
        torque : ndarray, shape (n,), optional
            Motor torques, N m, saturated first (:meth:`saturate`); None: the last applied ones.
        """
        tau = self._last_torque if torque is None else self.saturate(torque)
        _, acc = self._fun(self._s, tau, self._external_force(self.t))
        return np.asarray(acc).ravel()

    def true_state(self, features: np.ndarray | None = None) -> np.ndarray:
        """Controller-layout state ``[p, v, eta, omega, gamma, c_beta]`` without noise.

        Parameters
        ----------
        features : ndarray (P, 6) or (P, 3), optional
            World positions of the features, m; ``c_beta`` is computed from
            the pose with :func:`pnmpc.c_beta_from_pose`.  None gives P = 0.

        Returns
        -------
        ndarray (12 + n + P,)
        """
        return self._controller_state(self._s[:12], self.thrusts, features)

    def measured_state(self, features: np.ndarray | None = None) -> np.ndarray:
        """Like :meth:`true_state`, with the estimate noise of the disturbances added.

        ``c_beta`` is computed from the noisy pose.  Draws from :attr:`rng`
        only when the noise is active.

        Parameters
        ----------
        features : ndarray, shape (P, 6) or (P, 3), optional
            Features ``[M_j, M_j_dot]`` or ``M_j`` in W, m (as :meth:`true_state`); None gives P = 0.

        Returns
        -------
        ndarray, shape (12 + n + P,)
        """
        noise = self.disturbances.estimate_noise
        body = self._s[:12].copy()
        gamma = self.thrusts
        if self._noisy:
            body += self._body_std * self.rng.standard_normal(12)
            gamma = np.maximum(gamma + noise.thrust * self.rng.standard_normal(gamma.size), 0.0)
        return self._controller_state(body, gamma, features)

    def _controller_state(self, body, gamma, features) -> np.ndarray:
        if features is None:
            return np.concatenate([body, gamma])
        feats = np.asarray(features, dtype=float)
        feats = np.atleast_2d(feats)
        if feats.shape[1] == 3:
            feats = np.hstack([feats, np.zeros_like(feats)])
        x = np.concatenate([body, gamma, np.zeros(feats.shape[0])])
        if feats.shape[0]:
            x[12 + gamma.size :] = c_beta_from_pose(self.platform, x, feats)
        return x

    # ------------------------------------------------------------------ dynamics
    def saturate(self, torque: np.ndarray) -> np.ndarray:
        """Clip torques to the platform's motor limits, N m, (n,).

        Parameters
        ----------
        torque : array_like, shape (n,)
            Motor torques, N m; clipped to ``[torque_min, torque_max]`` per rotor (NaN stays NaN).
        """
        # minimum(maximum()) is np.clip's result (NaN included) at a fraction of its call overhead.
        return np.minimum(np.maximum(np.asarray(torque, dtype=float), self._tau_lo), self._tau_hi)

    def derivative(
        self, body: np.ndarray, rotor_speeds: np.ndarray, torque: np.ndarray, external_force: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The plant's right-hand side (what the RK4 sub-steps integrate).

        Parameters
        ----------
        body : (12,) ``[p, v, eta, omega]``
        rotor_speeds : (n,), rad/s
        torque : (n,), N m (used as given: saturate it first if needed)
        external_force : (3,), N in W, optional (the gust)

        Returns
        -------
        body_dot : (12,)
        w_dot : (n,), rad/s^2
        """
        fe = np.zeros(3) if external_force is None else np.asarray(external_force, dtype=float)
        s = np.concatenate([np.asarray(body, dtype=float), np.asarray(rotor_speeds, dtype=float)])
        out = np.asarray(self._rhs(s, np.asarray(torque, dtype=float), fe)).ravel()
        return out[:12], out[12:]

    def _external_force(self, t0: float) -> np.ndarray:
        """World force per sub-step of the period starting at ``t0``, (3, n_substeps), N."""
        gust = self.disturbances.gust
        if gust is None:
            return np.zeros((3, self.n_substeps))
        return gust.force_at(t0 + self._sub_offsets).T

    def step(self, torque: np.ndarray) -> PlantStep:
        """Hold ``torque`` (n,), N m, for one control period and advance the plant.

        The torques are saturated first; a command that is not finite is refused
        (the caller decides what a non-finite command means).

        Parameters
        ----------
        torque : array_like, shape (n,)
            Commanded motor torques, N m, finite; clipped to ``[torque_min, torque_max]`` (:meth:`saturate`).

        Returns
        -------
        PlantStep

        Raises
        ------
        ScenarioError
            (a ``ValueError``) If ``torque`` is not ``n`` finite values.
        """
        torque = np.asarray(torque, dtype=float)
        if torque.shape != (self.platform.n_rotors,) or not np.isfinite(torque).all():
            raise ScenarioError(
                f"torque must be {self.platform.n_rotors} finite values (N m), got {short_repr(torque)}"
            )
        tau = self.saturate(torque)
        saturated = (torque < self._tau_lo) | (torque > self._tau_hi)
        s0, tau_in, f_ext = self._period.inputs
        s0[:] = self._s
        tau_in[:] = tau
        if self.disturbances.gust is not None:
            # (n_substeps, 3) C order is the (3, n_substeps) argument's column-major layout.
            f_ext[:] = self._external_force(self.t).T
        self._period()
        s1, acc0 = self._period.outputs
        self._s = s1.copy()
        self._steps += 1
        self._last_torque = tau
        return PlantStep(t=self.t, applied_torque=tau, saturated=saturated, acceleration_start=acc0.copy())

    @property
    def layout(self) -> StateLayout:
        """Layout of the controller state for P = 0 (for reference)."""
        return StateLayout(self.platform.n_rotors, 0)
