"""The parts of a platform: propellers, rotors, the sensor and its camera intrinsics.

Immutable records; the numbers of :class:`Propeller` and
:class:`CameraIntrinsics` are declared with their ranges
(:func:`pnmpc._fields.quantity`) and checked when the record is built, from
Python or from a platform file alike.  All quantities are SI.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._fields import check_fields, quantity, record, record_error
from .errors import CameraConfigError, PlatformError, short_repr

__all__ = [
    "CameraIntrinsics",
    "PlatformPreset",
    "Propeller",
    "Rotor",
    "Sensor",
    "rotation_zyx",
]


def rotation_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, shape (3, 3).

    Angles in rad.  This is the convention of both the body attitude
    ``R_WB(eta)`` and the sensor mounting ``R_BS``.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _float_or_nan(value: Any) -> float:
    """``float(value)`` for a real number, NaN for anything else (refused by the caller's check)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _readonly(a: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr


@record
class Propeller:
    """Propeller and motor parameters of one rotor.

    Propeller model: thrust ``f = c_f w^2``, drag torque ``c_tau w^2``.
    Motor model: ``J_r w_dot = tau_m - c_tau w^2``.

    Attributes
    ----------
    thrust_coefficient : float
        ``c_f``, N/(rad/s)^2: thrust ``f = c_f w^2`` (file key `propeller.thrust_coefficient`, docs/formats.md).
    drag_coefficient : float
        ``c_tau``, N m/(rad/s)^2: drag torque ``c_tau w^2`` (file key `propeller.drag_coefficient`, docs/formats.md).
    rotor_inertia : float
        ``J_r``, kg m^2, of rotor and propeller (file key `propeller.rotor_inertia`, docs/formats.md).
    speed_min : float
        ``w_min``, rad/s: the lowest speed, so ``thrust_min = c_f w_min^2`` (file key `propeller.speed_min`,
        docs/formats.md).
    speed_max : float
        ``w_max``, rad/s: the highest speed; :attr:`speed_upper` may be lower (file key `propeller.speed_max`,
        docs/formats.md).
    torque_min : float
        ``tau_min``, N m: the lowest motor torque, the lower end of eq. 9 (file key `propeller.torque_min`,
        docs/formats.md).
    torque_max : float
        ``tau_max``, N m: the highest motor torque; it caps :attr:`speed_upper` at ``sqrt(tau_max / c_tau)``
        (file key `propeller.torque_max`, docs/formats.md).
    """

    error: ClassVar[type[PlatformError]] = PlatformError

    thrust_coefficient: float = quantity("thrust_coefficient")  # c_f, N/(rad/s)^2
    drag_coefficient: float = quantity("drag_coefficient")  # c_tau, N m/(rad/s)^2
    rotor_inertia: float = quantity("rotor_inertia")  # J_r, kg m^2
    speed_min: float = quantity("speed_min")  # w_min, rad/s
    speed_max: float = quantity("speed_max")  # w_max, rad/s
    torque_min: float = quantity("torque_min")  # tau_min, N m
    torque_max: float = quantity("torque_max")  # tau_max, N m

    def __post_init__(self) -> None:
        """Check every field against its range (:mod:`pnmpc._bounds`) and the limits against each other.

        Raises
        ------
        PlatformError
            Naming the field, e.g. ``Propeller.speed_min: speed_min (1200.0) must be < speed_max (1100.0), rad/s``.
        """
        check_fields(self)
        if self.speed_min >= self.speed_max:
            raise record_error(
                self, "speed_min", f"speed_min ({self.speed_min}) must be < speed_max ({self.speed_max}), rad/s"
            )
        if self.torque_min >= self.torque_max:
            raise record_error(
                self, "torque_min", f"torque_min ({self.torque_min}) must be < torque_max ({self.torque_max}), N m"
            )
        if self.speed_upper <= self.speed_min:
            raise record_error(
                self,
                "torque_max",
                f"torque_max {self.torque_max} N m cannot hold the rotor above speed_min "
                f"({self.speed_min} rad/s) against its drag",
            )
        if not self.thrust_max > self.thrust_min:  # equal once rounded: no thrust range to allocate in
            raise record_error(
                self,
                "speed_max",
                f"the thrust range c_f [speed_min^2, speed_upper^2] = [{self.thrust_min:.6g}, "
                f"{self.thrust_max:.6g}] N is empty (speed_upper = min(speed_max, sqrt(torque_max / c_tau)) = "
                f"{self.speed_upper:.6g} rad/s); widen the speed range or raise torque_max",
            )

    @property
    def kappa(self) -> float:
        """Drag-to-thrust ratio ``c_tau / c_f``, in m."""
        return self.drag_coefficient / self.thrust_coefficient

    @property
    def speed_upper(self) -> float:
        """Highest speed the motor can hold, in rad/s.

        The smaller of ``speed_max`` and the steady-state speed at maximum
        torque ``sqrt(tau_max / c_tau)`` (the paper's remark under eq. 8).
        """
        if self.torque_max <= 0.0:
            return self.speed_min
        return min(self.speed_max, math.sqrt(self.torque_max / self.drag_coefficient))

    @property
    def thrust_min(self) -> float:
        """Lower thrust bound ``c_f w_min^2``, in N."""
        return self.thrust_coefficient * self.speed_min**2

    @property
    def thrust_max(self) -> float:
        """Upper thrust bound ``c_f w_upper^2``, in N."""
        return self.thrust_coefficient * self.speed_upper**2


@dataclass(frozen=True, eq=False)
class Rotor:
    """One rotor: where it sits, where it pushes, which way it turns.

    Attributes
    ----------
    position : ndarray, shape (3,)
        ``r_i``, m: the rotor's position in B (file key `rotors[i].position`, docs/formats.md).
    axis : ndarray, shape (3,)
        ``a_i``: the unit thrust direction in B, normalised by the loader (file key `rotors[i].axis`, docs/formats.md).
    spin : int
        ``s_i``: +1 turns counter-clockwise about ``+a_i``, -1 clockwise; the drag moment is ``-s_i kappa f_i a_i``
        (file key `rotors[i].spin`, docs/formats.md).
    propeller : Propeller
        Its propeller and motor: the file's `propeller` defaults, overridden by this rotor's own keys.
    """

    position: np.ndarray  # r_i in B, m, shape (3,)
    axis: np.ndarray  # a_i in B, unit vector, shape (3,)
    spin: int  # +1: counter-clockwise about +a_i, -1: clockwise
    propeller: Propeller


@record
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted camera (the sensor's, and the virtual camera's).

    The ranges are those of :mod:`pnmpc._bounds` (``image_size``,
    ``focal_length``, ``principal_point``); a refused value raises
    :class:`pnmpc.errors.CameraConfigError` naming the field.

    Parameters
    ----------
    width, height : int
        Image size in pixels (whole numbers).
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels.
    """

    error: ClassVar[type[CameraConfigError]] = CameraConfigError

    width: int = quantity("image_size")  # px, a whole number
    height: int = quantity("image_size")  # px, a whole number
    fx: float = quantity("focal_length")  # px
    fy: float = quantity("focal_length")  # px
    cx: float = quantity("principal_point")  # px
    cy: float = quantity("principal_point")  # px

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("width", "height"):
            value = getattr(self, name)
            if value != int(value):
                raise record_error(self, name, f"must be a whole number of pixels, got {value}")
            object.__setattr__(self, name, int(value))

    @classmethod
    def from_fov(cls, fov_half_angle_rad: float, width: int = 640, height: int = 480) -> CameraIntrinsics:
        """Square-pixel intrinsics whose conic field of view fits the image.

        The cone of half angle ``alpha`` (the controller's field-of-view
        constraint) is inscribed in the shorter half-dimension of the image,
        so every point the controller keeps inside the cone is also inside
        the image: ``f = (min(width, height) / 2) / tan(alpha)``.

        Parameters
        ----------
        fov_half_angle_rad : float
            Half angle ``alpha`` of the cone, rad, in (0, pi/2).
        width, height : int
            Image size in pixels.

        Returns
        -------
        CameraIntrinsics
            With ``fx = fy = f`` and the principal point at the image centre.
        """
        alpha = _float_or_nan(fov_half_angle_rad)
        if not (0.0 < alpha < math.pi / 2):
            raise CameraConfigError(
                f"fov_half_angle_rad must be in (0, pi/2) rad, got {short_repr(fov_half_angle_rad)}"
            )
        if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or width <= 0:
            raise CameraConfigError(f"width must be an integer > 0 pixels, got {short_repr(width)}")
        if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height <= 0:
            raise CameraConfigError(f"height must be an integer > 0 pixels, got {short_repr(height)}")
        f = (min(width, height) / 2.0) / math.tan(alpha)
        return cls(int(width), int(height), f, f, width / 2.0, height / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """Camera matrix ``K`` (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class Sensor:
    """Perception sensor rigidly mounted on the body.

    Attributes
    ----------
    position : ndarray, shape (3,)
        ``r_S``, m: the origin of S in B (file key `sensor.position`, docs/formats.md).
    rotation : ndarray, shape (3, 3)
        ``R_BS``: the axes of S in B, the third column the optical axis ``z_S``
        (file key `sensor.rotation_rpy_deg`, in deg, docs/formats.md).
    fov_half_angle : float
        ``alpha``, rad: the half-angle of the conic field of view (file key `sensor.fov_half_angle_deg`, in deg,
        docs/formats.md).
    intrinsics : CameraIntrinsics or None
        The camera's pinhole model (file key `sensor.intrinsics`, docs/formats.md); None: the simulation uses
        ``CameraIntrinsics.from_fov(alpha)``.
    """

    position: np.ndarray  # r_S in B, m, shape (3,)
    rotation: np.ndarray  # R_BS, shape (3, 3)
    fov_half_angle: float  # alpha, rad
    intrinsics: CameraIntrinsics | None = None  # pinhole model, optional

    @property
    def optical_axis(self) -> np.ndarray:
        """``z_S`` expressed in B, shape (3,)."""
        return self.rotation[:, 2]

    @property
    def cos_fov(self) -> float:
        """``cos(alpha)``: the lower bound of every ``c_beta``."""
        return math.cos(self.fov_half_angle)


class PlatformPreset(enum.Enum):
    """Platforms shipped with pnmpc (YAML files in ``pnmpc/presets``)."""

    QUAD_X = "quad_x"
    HEX_TILTED = "hex_tilted"
