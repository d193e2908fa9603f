"""The MuJoCo plant (``plant.engine: mujoco``): an independent rigid-body engine under pnmpc's motors.

MuJoCo integrates the vehicle (:mod:`pnmpc.sim.mjcf`: a free body with the
platform's true mass and inertia, quaternion attitude, ground contact through
four landing feet) with its RK4 integrator at the physics step ``substep_s``
(1 ms by default, so >= 1 kHz).  The motors stay at torque level and run
beside it, one physics step at a time:

* each motor obeys ``J_r w_dot = tau_m - c_tau w^2`` (``docs/formats.md``),
  with ``tau_m`` saturated at ``[tau_min, tau_max]`` and ``w`` held in the
  platform's speed bounds as the built-in plant does (at a bound, a derivative
  that would leave the interval is zero).  With the torque held, this Riccati
  equation has a closed-form solution (:func:`motor_speeds`): the speeds at
  the end of every physics step of the period come from one vectorised
  evaluation, exact, and monotone towards ``sqrt(tau_m / c_tau)``, so that
  clipping at the bounds is exact too;
* rotor ``i`` then applies the thrust ``f_i = c_f w_i^2`` along its own axis
  and its reaction moment ``-s_i kappa f_i a_i`` through its site actuator,
  with the mean of ``w^2`` over the step (trapezoid), which keeps the force
  second-order accurate across the step.

Mismatch and disturbances (:class:`pnmpc.sim.plant.PlantDisturbances`) act as
in the built-in plant: the true mass and inertia go into the MJCF; linear drag,
the gust, and (with ``rotor_inertia_effects``) the rotors' gyroscopic and
acceleration-reaction torques are applied as external wrenches
(``xfrc_applied``) every physics step; the estimate noise is added to the state
handed to the controller.

The attitude is reported as ZYX Euler angles computed from MuJoCo's
quaternion, the yaw unwrapped (continuous across +-pi); MuJoCo itself has no
Euler singularity.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MissingExtraError, ScenarioError, short_repr
from ..platform import CameraIntrinsics, Platform, rotation_zyx
from .mjcf import SceneOptions, feet_height, quat_from_matrix, scene_mjcf
from .plant import DEFAULT_SUBSTEP_S, PlantDisturbances, PlantStep, _true_platform, checked_periods

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["MujocoPlant", "import_mujoco_physics"]

_EXTRA_HINT = "install the optional extra: pip install 'pnmpc[mujoco]'"


def import_mujoco_physics() -> Any:
    """``mujoco``, after the offscreen GL platform has been chosen if rendering can run here.

    Physics alone needs no OpenGL: when no offscreen context can be made,
    mujoco is imported anyway and only rendering fails later (with
    :class:`pnmpc.errors.RenderingUnavailableError`).
    """
    try:
        from ..perception.render_backend import rendering_skip_reason

        rendering_skip_reason()  # selects MUJOCO_GL before the first import of mujoco
        import mujoco
    except ImportError as exc:
        raise MissingExtraError(f"plant.engine: mujoco needs the mujoco package: {_EXTRA_HINT}") from exc
    return mujoco


def motor_speeds(w0: np.ndarray, tau: np.ndarray, c_tau: np.ndarray, J_r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Exact solution of ``J_r w_dot = tau - c_tau w^2`` from ``w0`` at times ``t``, (len(t), n), rad/s.

    For ``tau > 0`` the speed tends monotonically to ``w_inf = sqrt(tau / c_tau)``
    at the rate ``k = sqrt(tau c_tau) / J_r``: ``w = w_inf tanh(k t + atanh(w0 / w_inf))``
    from below, ``w_inf coth(k t + acoth(w0 / w_inf))`` from above; for
    ``tau = 0``, ``w = w0 / (1 + c_tau w0 t / J_r)``.  (Speed bounds: clip the result.)
    """
    t = np.asarray(t, dtype=float)[:, None]
    spin = tau > 1e-12
    tau_s = np.where(spin, tau, 1.0)
    w_inf = np.sqrt(tau_s / c_tau)
    k = np.sqrt(tau_s * c_tau) / J_r
    r = w0 / w_inf
    below = r < 1.0
    edge = 1.0 - 1e-15
    if below.all():  # every rotor spinning up (or holding): the other branch is not needed, same numbers
        th = np.tanh(k * t + np.arctanh(np.minimum(r, edge)))
        driven = w_inf * th
    else:
        phi = np.arctanh(np.where(below, np.minimum(r, edge), np.minimum(1.0 / np.maximum(r, 1.0), edge)))
        th = np.tanh(k * t + phi)
        driven = w_inf * np.where(below, th, 1.0 / th)
    if spin.all():  # the usual case (torque_min > 0, or every motor driven)
        return driven
    coasting = w0 / (1.0 + c_tau * w0 * t / J_r)
    return np.where(spin, driven, coasting)


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """``[roll, pitch, yaw]`` of ``R_WB = Rz(yaw) Ry(pitch) Rx(roll)``, rad (yaw in (-pi, pi])."""
    r00, _, _, r10, _, _, r20, r21, r22 = np.asarray(R, dtype=float).ravel().tolist()
    return np.array([math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)])


class MujocoPlant:
    """Multirotor in MuJoCo, driven by motor torques.

    Parameters
    ----------
    platform : Platform
        The nominal platform (the controller's).
    control_period_s : float
        Zero-order-hold period of the torque command, s (> 0).
    substep_s : float
        Largest physics step, s; the period is split into equal steps.
    disturbances : PlantDisturbances, optional
    rng : numpy.random.Generator or int, optional
        Source of the state-estimate noise.
    n_tags : int
        Tags (mocap bodies) in the scene, one per feature.
    tag_size_m : float
        Edge of the tags' black squares, m.
    onboard : CameraIntrinsics, optional
        Intrinsics of the rendered onboard camera (default: the platform's).

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    mjcf : str
        The generated MJCF.
    """

    def __init__(
        self,
        platform: Platform,
        control_period_s: float,
        *,
        substep_s: float = DEFAULT_SUBSTEP_S,
        disturbances: PlantDisturbances | None = None,
        rng: np.random.Generator | int | None = None,
        n_tags: int = 0,
        tag_size_m: float = 0.1,
        onboard: CameraIntrinsics | None = None,
    ) -> None:
        mujoco = self._mj = import_mujoco_physics()
        control_period_s, substep_s = checked_periods("MujocoPlant", control_period_s, substep_s)
        self.platform = platform
        self.disturbances = disturbances if disturbances is not None else PlantDisturbances()
        self.true_platform = true = _true_platform(platform, self.disturbances)
        self.control_period_s = float(control_period_s)
        self.n_substeps = max(1, math.ceil(self.control_period_s / substep_s - 1e-9))
        self.substep_s = self.control_period_s / self.n_substeps
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
        if onboard is None:
            s = platform.sensor
            onboard = s.intrinsics if s.intrinsics is not None else CameraIntrinsics.from_fov(s.fov_half_angle)
        self.onboard = onboard
        self.mjcf, assets = scene_mjcf(true, SceneOptions(self.substep_s, int(n_tags), float(tag_size_m), onboard))
        self.model = mujoco.MjModel.from_xml_string(self.mjcf, assets)
        self.data = mujoco.MjData(self.model)
        self._body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "vehicle")
        self._tag_mocap = [
            int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"tag{j}")])
            for j in range(int(n_tags))
        ]
        rotors = true.rotors
        self._c_f = np.array([r.propeller.thrust_coefficient for r in rotors])
        self._c_tau = np.array([r.propeller.drag_coefficient for r in rotors])
        self._J_r = np.array([r.propeller.rotor_inertia for r in rotors])
        self._spin_axes = np.array([r.spin * r.axis for r in rotors]).T  # s_i a_i, (3, n)
        self._tau_lo, self._tau_hi = platform.torque_bounds
        self._w_lo, self._w_hi = platform.speed_bounds
        self._drag = np.asarray(self.disturbances.linear_drag, dtype=float)
        self._sub_ends = self.substep_s * np.arange(1, self.n_substeps + 1)
        self._wrench = bool(
            np.any(self._drag > 0) or self.disturbances.gust is not None or self.disturbances.rotor_inertia_effects
        )
        # The disturbances are frozen: whether the estimate is noisy is known now.
        self._noisy = self.disturbances.estimate_noise.active
        self._body_std = self.disturbances.estimate_noise.body_std
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: Scenario, rng: np.random.Generator | None = None) -> MujocoPlant:
        """The plant of a scenario (its platform, step, disturbances, tags and camera)."""
        from .parts import rendered_intrinsics

        return cls(
            scenario.platform,
            scenario.control_period_s,
            substep_s=scenario.plant.substep_s,
            disturbances=scenario.plant.disturbances,
            rng=rng,
            n_tags=scenario.n_features,
            tag_size_m=scenario.camera.tag_size_m,
            onboard=rendered_intrinsics(scenario),
        )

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
        """Set the state (as :meth:`pnmpc.sim.plant.Plant.reset`); rotor speeds default to hover."""
        body = np.concatenate([position, velocity, attitude, angular_rate]).astype(float)
        if body.shape != (12,):
            raise ScenarioError("position, velocity, attitude and angular_rate must have 3 values each")
        n = self.platform.n_rotors
        w = (
            self.true_platform.speed_from_thrust(self.platform.hover_thrusts())
            if rotor_speeds is None
            else np.asarray(rotor_speeds, dtype=float)
        )
        if w.shape != (n,):
            raise ScenarioError(f"rotor_speeds must have shape ({n},), got {w.shape}")
        mj, d = self._mj, self.data
        mj.mj_resetData(self.model, d)
        d.qpos[0:3] = body[0:3]
        d.qpos[3:7] = quat_from_matrix(rotation_zyx(*body[6:9]))
        d.qvel[0:3] = body[3:6]
        d.qvel[3:6] = body[9:12]
        self._w = np.clip(w, self._w_lo, self._w_hi)
        self._t0 = float(t)
        self._steps = 0
        self._yaw = float(body[8])
        d.ctrl[:] = self._c_f * self._w**2
        mj.mj_forward(self.model, d)
        self._update_body()

    @property
    def t(self) -> float:
        """Plant time, s (start time plus whole control periods)."""
        return self._t0 + self._steps * self.control_period_s

    @property
    def mujoco(self) -> Any:
        """The ``mujoco`` module (imported after the GL platform was chosen)."""
        return self._mj

    @property
    def n_tags(self) -> int:
        """Number of tags (mocap bodies) in the scene."""
        return len(self._tag_mocap)

    @property
    def resting_height(self) -> float:
        """Height of B's origin when the vehicle stands level on its feet, m."""
        return feet_height(self.true_platform)

    def _update_body(self) -> None:
        d = self.data
        eta = euler_zyx(self.R_WB)
        eta[2] = self._yaw + (eta[2] - self._yaw + math.pi) % (2.0 * math.pi) - math.pi
        self._yaw = float(eta[2])
        qvel = d.qvel
        self._body = np.concatenate([d.qpos[0:3], qvel[0:3], eta, qvel[3:6]])

    @property
    def body(self) -> np.ndarray:
        """``[p, v, eta, omega]`` (12,): ZYX Euler angles, yaw unwrapped, omega in B (a copy)."""
        return self._body.copy()

    @property
    def R_WB(self) -> np.ndarray:
        """Attitude (3, 3), from the quaternion (``xmat`` lags ``qpos`` by one step after ``mj_step``)."""
        R = np.empty(9)
        self._mj.mju_quat2Mat(R, self.data.qpos[3:7])  # normalises the quaternion itself
        return R.reshape(3, 3)

    @property
    def rotor_speeds(self) -> np.ndarray:
        """``w`` (n,), rad/s (a copy)."""
        return self._w.copy()

    @property
    def thrusts(self) -> np.ndarray:
        """``gamma = c_f w^2`` (n,), N (the true coefficients)."""
        return self._c_f * self._w**2

    def true_state(self, features: np.ndarray | None = None) -> np.ndarray:
        """``[p, v, eta, omega, gamma]`` (12 + n,), without noise."""
        return np.concatenate([self.body, self.thrusts])

    def measured_state(self, features: np.ndarray | None = None) -> np.ndarray:
        """Like :meth:`true_state`, with the estimate noise of the disturbances (same draws as the built-in plant)."""
        noise = self.disturbances.estimate_noise
        body, gamma = self.body, self.thrusts
        if self._noisy:
            body += self._body_std * self.rng.standard_normal(12)
            gamma = np.maximum(gamma + noise.thrust * self.rng.standard_normal(gamma.size), 0.0)
        return np.concatenate([body, gamma])

    def set_tags(self, positions: np.ndarray) -> None:
        """Move the tags' centres to ``positions`` (P, 3) in W, m (face up)."""
        for j, mocap in enumerate(self._tag_mocap):
            self.data.mocap_pos[mocap] = positions[j]

    # ------------------------------------------------------------------ dynamics
    def saturate(self, torque: np.ndarray) -> np.ndarray:
        """Clip torques to the motor limits, N m, (n,)."""
        # minimum(maximum()) is np.clip's result (NaN included) at a fraction of its call overhead.
        return np.minimum(np.maximum(np.asarray(torque, dtype=float), self._tau_lo), self._tau_hi)

    def _w_dot(self, w: np.ndarray, tau: np.ndarray) -> np.ndarray:
        raw = (tau - self._c_tau * w**2) / self._J_r
        held = ((w <= self._w_lo) & (raw < 0)) | ((w >= self._w_hi) & (raw > 0))
        return np.where(held, 0.0, raw)

    def _apply_wrench(self, t: float, w: np.ndarray, w_dot: np.ndarray) -> None:
        d = self.data
        R = self.R_WB
        force = np.zeros(3)
        torque_B = np.zeros(3)
        if np.any(self._drag > 0):
            force -= R @ (self._drag * (R.T @ d.qvel[0:3]))
        gust = self.disturbances.gust
        if gust is not None:
            force += gust.force_at(t)[0]
        if self.disturbances.rotor_inertia_effects:
            h_rot = self._spin_axes @ (self._J_r * w)
            torque_B = -np.cross(d.qvel[3:6], h_rot) - self._spin_axes @ (self._J_r * w_dot)
        d.xfrc_applied[self._body_id, 0:3] = force
        d.xfrc_applied[self._body_id, 3:6] = R @ torque_B

    def step(self, torque: np.ndarray) -> PlantStep:
        """Hold ``torque`` (n,), N m, for one control period (saturated first)."""
        torque = np.asarray(torque, dtype=float)
        n = self.platform.n_rotors
        if torque.shape != (n,) or not np.isfinite(torque).all():
            raise ScenarioError(f"torque must be {n} finite values (N m), got {short_repr(torque)}")
        tau = self.saturate(torque)
        saturated = (torque < self._tau_lo) | (torque > self._tau_hi)
        mj, m, d, h = self._mj, self.model, self.data, self.substep_s
        t0 = self.t
        # The acceleration at the start of the period, for the log (one forward pass).
        d.ctrl[:] = self.thrusts
        if self._wrench:
            self._apply_wrench(t0, self._w, self._w_dot(self._w, tau))
        mj.mj_forward(m, d)
        acc0 = d.qacc[0:3].copy()
        W = np.empty((self.n_substeps + 1, n))
        W[0] = self._w
        W[1:] = np.minimum(
            np.maximum(motor_speeds(self._w, tau, self._c_tau, self._J_r, self._sub_ends), self._w_lo), self._w_hi
        )
        W2 = W**2
        thrust = self._c_f * 0.5 * (W2[:-1] + W2[1:])  # the mean of c_f w^2 over each step (trapezoid)
        ctrl = d.ctrl  # one view of MjData's buffer for the sub-steps
        for k in range(self.n_substeps):
            ctrl[:] = thrust[k]
            if self._wrench:
                self._apply_wrench(t0 + k * h, 0.5 * (W[k] + W[k + 1]), (W[k + 1] - W[k]) / h)
            mj.mj_step(m, d)
        self._w = W[-1].copy()
        self._steps += 1
        self._update_body()
        return PlantStep(t=self.t, applied_torque=tau, saturated=saturated, acceleration_start=acc0)
