"""Model mismatch and disturbances of the simulated plant (both engines).

:class:`PlantDisturbances` holds what makes the plant differ from the
controller's model: scaled mass, inertia and propeller coefficients, linear
drag, the rotors' inertia effects, a gust, and noise on the state estimate
(:class:`EstimateNoise`).  :mod:`pnmpc.sim.plant` (the built-in engine) and
:mod:`pnmpc.sim.mujoco_plant` apply them; all are off by default.
"""

from __future__ import annotations

from dataclasses import replace
from typing import ClassVar

import numpy as np

from .._bounds import BOUNDS, Bound, FieldValueError
from .._fields import FieldSpec, check_fields, check_value, flag, not_a_key, quantity, record
from ..errors import ScenarioError
from ..platform import Platform

__all__ = ["EstimateNoise", "Gust", "PlantDisturbances", "checked_periods"]

Vec3 = tuple[float, float, float]

#: The control periods a plant accepts: those of the files' control rates (``control_rate_hz``).
_CONTROL_PERIOD = Bound(1.0 / BOUNDS["control_rate_hz"].hi, 1.0 / BOUNDS["control_rate_hz"].lo, "s")


def checked_periods(owner: str, control_period_s: float, substep_s: float) -> tuple[float, float]:
    """A plant's control period and physics step, checked against the file ranges.

    Raises
    ------
    ScenarioError
        Naming ``owner.control_period_s`` or ``owner.substep_s``, the range and the value.
    """
    try:
        period = check_value(FieldSpec(bound=_CONTROL_PERIOD), control_period_s, "control_period_s")
        step = check_value(FieldSpec(bound=BOUNDS["plant.substep_s"]), substep_s, "substep_s")
    except FieldValueError as exc:
        raise ScenarioError(f"{owner}.{exc.field}: {exc.reason}", field=exc.field, reason=exc.reason) from None
    return float(period), float(step)


@record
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

    error: ClassVar[type[ScenarioError]] = ScenarioError

    # The ranges of the plant.gust.* file keys (pnmpc._bounds): the API and the files agree.
    start_s: float = quantity("plant.gust.start_s")
    duration_s: float = quantity("plant.gust.duration_s")
    force_n: Vec3 = quantity("plant.gust.force", length=3)

    def __post_init__(self) -> None:
        check_fields(self)

    def force_at(self, t: np.ndarray) -> np.ndarray:
        """Force at times ``t`` (K,), shape (K, 3), N.

        Parameters
        ----------
        t : float or ndarray, shape (K,)
            Times, s; the force is ``force_n`` for ``start_s <= t < start_s + duration_s`` (both
            edges moved 1 ns earlier, below any sub-step's rounding), zero elsewhere.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        # Sub-step times are built as t0 + k h and land a few ulps off the
        # window's edges: compare with a tolerance far below any sub-step.
        eps = 1e-9
        on = (t >= self.start_s - eps) & (t < self.start_s + self.duration_s - eps)
        return on[:, None] * np.asarray(self.force_n)[None, :]


@record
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

    error: ClassVar[type[ScenarioError]] = ScenarioError

    position: Vec3 = quantity("plant.estimate_noise.position", length=3, scalar_ok=True, default=(0.0, 0.0, 0.0))
    velocity: Vec3 = quantity("plant.estimate_noise.velocity", length=3, scalar_ok=True, default=(0.0, 0.0, 0.0))
    attitude: Vec3 = quantity("plant.estimate_noise.attitude", length=3, scalar_ok=True, default=(0.0, 0.0, 0.0))
    angular_rate: Vec3 = quantity(
        "plant.estimate_noise.angular_rate", length=3, scalar_ok=True, default=(0.0, 0.0, 0.0)
    )
    thrust: float = quantity("plant.estimate_noise.thrust", default=0.0)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def body_std(self) -> np.ndarray:
        """The 12 standard deviations of ``[p, v, eta, omega]``."""
        return np.concatenate([self.position, self.velocity, self.attitude, self.angular_rate])

    @property
    def active(self) -> bool:
        return bool(np.any(self.body_std > 0.0) or self.thrust > 0.0)


@record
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

    error: ClassVar[type[ScenarioError]] = ScenarioError

    # The ranges of the plant.* file keys (pnmpc._bounds): the API and the files agree.
    mass_scale: float = quantity("plant.mass_scale", default=1.0)
    inertia_scale: Vec3 = quantity("plant.inertia_scale", length=3, scalar_ok=True, default=(1.0, 1.0, 1.0))
    thrust_coefficient_scale: float = quantity("plant.thrust_coefficient_scale", default=1.0)
    drag_coefficient_scale: float = quantity("plant.drag_coefficient_scale", default=1.0)
    rotor_inertia_scale: float = quantity("plant.rotor_inertia_scale", default=1.0)
    linear_drag: Vec3 = quantity("plant.linear_drag", length=3, scalar_ok=True, default=(0.0, 0.0, 0.0))
    rotor_inertia_effects: bool = flag(default=False)
    gust: Gust | None = not_a_key(default=None)
    estimate_noise: EstimateNoise = not_a_key(default_factory=EstimateNoise)

    def __post_init__(self) -> None:
        check_fields(self)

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
