"""Model mismatch and disturbances of the simulated plant (both engines).

:class:`PlantDisturbances` holds what makes the plant differ from the
controller's model: scaled mass, inertia and propeller coefficients, linear
drag, the rotors' inertia effects, a gust, and noise on the state estimate
(:class:`EstimateNoise`).  :mod:`pnmpc.sim.plant` (the built-in engine) and
:mod:`pnmpc.sim.mujoco_plant` apply them; all are off by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from .._bounds import FINITE, FieldValueError, vector3
from ..errors import ScenarioError, short_repr
from ..platform import Platform

__all__ = ["EstimateNoise", "Gust", "PlantDisturbances"]

Vec3 = tuple[float, float, float]


def _vec3(value: float | Sequence[float], name: str) -> Vec3:
    try:
        return vector3(value, FINITE, name, scalar_ok=True)  # type: ignore[return-value]
    except FieldValueError as exc:
        raise ScenarioError(f"{exc.field}: {exc.reason}", field=exc.field, reason=exc.reason) from None


@dataclass(frozen=True)
class Gust:
    """A constant world-frame force acting over a time window.

    Attributes
    ----------
    start_s : float
        Time the gust starts, s (>= 0).
    duration_s : float
        How long it lasts, s (> 0).
    force_n : tuple of 3 float
        Force on the body in W, N.
    """

    start_s: float
    duration_s: float
    force_n: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_n", _vec3(self.force_n, "gust force_n"))
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ScenarioError(f"gust start_s must be >= 0 s, got {short_repr(self.start_s)}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ScenarioError(f"gust duration_s must be > 0 s, got {short_repr(self.duration_s)}")

    def force_at(self, t: np.ndarray) -> np.ndarray:
        """Force at times ``t`` (K,), shape (K, 3), N."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        # Sub-step times are built as t0 + k h and land a few ulps off the
        # window's edges: compare with a tolerance far below any sub-step.
        eps = 1e-9
        on = (t >= self.start_s - eps) & (t < self.start_s + self.duration_s - eps)
        return on[:, None] * np.asarray(self.force_n)[None, :]


@dataclass(frozen=True)
class EstimateNoise:
    """Standard deviations of the noise on the state handed to the controller.

    Each entry is one value for all three components, or three values.  The
    noise is white (drawn afresh every control step) and Gaussian.

    Attributes
    ----------
    position : m
    velocity : m/s
    attitude : rad
    angular_rate : rad/s
    thrust : N, on every propeller force
    """

    position: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    attitude: Vec3 = (0.0, 0.0, 0.0)
    angular_rate: Vec3 = (0.0, 0.0, 0.0)
    thrust: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "attitude", "angular_rate"):
            v = _vec3(getattr(self, name), name)
            if min(v) < 0.0:
                raise ScenarioError(f"estimate noise {name} must be >= 0, got {v}")
            object.__setattr__(self, name, v)
        if not (math.isfinite(self.thrust) and self.thrust >= 0.0):
            raise ScenarioError(f"estimate noise thrust must be >= 0 N, got {short_repr(self.thrust)}")

    @property
    def body_std(self) -> np.ndarray:
        """The 12 standard deviations of ``[p, v, eta, omega]``."""
        return np.concatenate([self.position, self.velocity, self.attitude, self.angular_rate])

    @property
    def active(self) -> bool:
        return bool(np.any(self.body_std > 0.0) or self.thrust > 0.0)


@dataclass(frozen=True)
class PlantDisturbances:
    """Model mismatch and disturbances of the plant; the defaults are all off.

    Attributes
    ----------
    mass_scale : float
        True mass = ``mass_scale * platform.mass`` (> 0).
    thrust_coefficient_scale, drag_coefficient_scale, rotor_inertia_scale : float
        True ``c_f``, ``c_tau``, ``J_r`` of every rotor = these times the
        platform's (> 0).
    inertia_scale : tuple of 3 float
        True inertia = ``diag(s) J diag(s)`` with ``s = sqrt(inertia_scale)``,
        i.e. the diagonal scales by ``inertia_scale`` (each > 0).
    linear_drag : tuple of 3 float
        Body-frame linear drag coefficients ``D``, N s/m (>= 0):
        ``F_B = -diag(D) R_WB^T v``.
    rotor_inertia_effects : bool
        Add the rotors' gyroscopic and acceleration-reaction torques.
    gust : Gust or None
    estimate_noise : EstimateNoise
    """

    mass_scale: float = 1.0
    inertia_scale: Vec3 = (1.0, 1.0, 1.0)
    thrust_coefficient_scale: float = 1.0
    drag_coefficient_scale: float = 1.0
    rotor_inertia_scale: float = 1.0
    linear_drag: Vec3 = (0.0, 0.0, 0.0)
    rotor_inertia_effects: bool = False
    gust: Gust | None = None
    estimate_noise: EstimateNoise = field(default_factory=EstimateNoise)

    def __post_init__(self) -> None:
        for name in ("mass_scale", "thrust_coefficient_scale", "drag_coefficient_scale", "rotor_inertia_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ScenarioError(f"{name} must be > 0, got {short_repr(value)}")
        scale = _vec3(self.inertia_scale, "inertia_scale")
        if min(scale) <= 0.0:
            raise ScenarioError(f"inertia_scale must be > 0, got {scale}")
        object.__setattr__(self, "inertia_scale", scale)
        drag = _vec3(self.linear_drag, "linear_drag")
        if min(drag) < 0.0:
            raise ScenarioError(f"linear_drag must be >= 0 N s/m, got {drag}")
        object.__setattr__(self, "linear_drag", drag)

    @property
    def nominal(self) -> bool:
        """True when the plant equals the controller's model (no mismatch, no disturbance)."""
        return self == PlantDisturbances()


def _true_platform(platform: Platform, dist: PlantDisturbances) -> Platform:
    """The platform with the plant's true mass, inertia and propeller coefficients (the platform itself when nominal)."""
    scales = (dist.thrust_coefficient_scale, dist.drag_coefficient_scale, dist.rotor_inertia_scale)
    if dist.mass_scale == 1.0 and dist.inertia_scale == (1.0, 1.0, 1.0) and scales == (1.0, 1.0, 1.0):
        return platform
    s = np.sqrt(np.asarray(dist.inertia_scale))
    inertia = np.diag(s) @ platform.inertia @ np.diag(s)
    inertia.setflags(write=False)
    rotors = tuple(
        replace(
            r,
            propeller=replace(
                r.propeller,
                thrust_coefficient=r.propeller.thrust_coefficient * scales[0],
                drag_coefficient=r.propeller.drag_coefficient * scales[1],
                rotor_inertia=r.propeller.rotor_inertia * scales[2],
            ),
        )
        for r in platform.rotors
    )
    return replace(platform, mass=platform.mass * dist.mass_scale, inertia=inertia, rotors=rotors)
