"""Multirotor platform description: geometry, mass, propellers, motors and sensor.

A :class:`Platform` is immutable data, loaded from the YAML format of
``CONVENTIONS.md`` (or from a shipped preset).  It derives everything the
model and the controller need from the parameters: the allocation matrix
``G`` (6 x n), the hover forces, the thrust limits and both kinds of bound on
the input ``u = gamma_dot`` (constant, and the state-dependent motor-torque
bound of the paper's eq. 9).

All quantities are SI: m, s, kg, N, N m, rad.
"""

from __future__ import annotations

import enum
import hashlib
import math
import re
from dataclasses import dataclass, field, fields
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ._bounds import bound as _bound
from ._keyed_parser import KeyedParser
from ._yaml_io import is_file, load_yaml, parse_yaml, read_text_file  # noqa: F401 - load_yaml re-exported
from .errors import CameraConfigError, PlatformError, short_repr

__all__ = [
    "CameraIntrinsics",
    "Platform",
    "PlatformPreset",
    "Propeller",
    "Rotor",
    "Sensor",
    "rotation_zyx",
]

DEFAULT_GRAVITY = 9.81  # m/s^2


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


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Propeller:
    """Propeller and motor parameters of one rotor.

    Propeller model: thrust ``f = c_f w^2``, drag torque ``c_tau w^2``.
    Motor model: ``J_r w_dot = tau_m - c_tau w^2``.
    """

    thrust_coefficient: float  # c_f, N/(rad/s)^2
    drag_coefficient: float  # c_tau, N m/(rad/s)^2
    rotor_inertia: float  # J_r, kg m^2
    speed_min: float  # w_min, rad/s
    speed_max: float  # w_max, rad/s
    torque_min: float  # tau_min, N m
    torque_max: float  # tau_max, N m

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
    """One rotor: where it sits, where it pushes, which way it turns."""

    position: np.ndarray  # r_i in B, m, shape (3,)
    axis: np.ndarray  # a_i in B, unit vector, shape (3,)
    spin: int  # +1: counter-clockwise about +a_i, -1: clockwise
    propeller: Propeller


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted camera (the sensor's, and the virtual camera's).

    Parameters
    ----------
    width, height : int
        Image size in pixels, > 0.
    fx, fy : float
        Focal lengths in pixels, > 0.
    cx, cy : float
        Principal point in pixels.
    """

    width: int  # px
    height: int  # px
    fx: float  # px
    fy: float  # px
    cx: float  # px
    cy: float  # px

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise CameraConfigError(f"{name} must be an integer > 0 pixels, got {short_repr(value)}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy"):
            raw = getattr(self, name)
            value = _float_or_nan(raw)
            if not (math.isfinite(value) and value > 0.0):
                raise CameraConfigError(f"{name} must be a finite number > 0 pixels, got {short_repr(raw)}")
            object.__setattr__(self, name, value)
        for name in ("cx", "cy"):
            raw = getattr(self, name)
            value = _float_or_nan(raw)
            if not math.isfinite(value):
                raise CameraConfigError(f"{name} must be finite, got {short_repr(raw)}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_fov(
        cls, fov_half_angle_rad: float, width: int = 640, height: int = 480
    ) -> CameraIntrinsics:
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
    """Perception sensor rigidly mounted on the body."""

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


@dataclass(frozen=True)
class Platform:
    """A multirotor with ``n >= 4`` rotors and one perception sensor.

    Build it with :meth:`from_yaml`, :meth:`preset` or :meth:`from_dict`; the
    constructor itself does not validate.
    """

    name: str
    mass: float  # kg
    inertia: np.ndarray  # J, kg m^2, shape (3, 3), symmetric positive definite
    gravity: float  # g, m/s^2
    rotors: tuple[Rotor, ...]
    sensor: Sensor
    source: str = field(default="<dict>", compare=False)  # file it was read from

    # ------------------------------------------------------------ constructors
    @classmethod
    def preset(cls, name: str | PlatformPreset) -> "Platform":
        """Load a shipped preset, e.g. ``"quad_x"`` or ``"hex_tilted"``."""
        try:
            if not isinstance(name, (PlatformPreset, str)):  # Enum's own error would repr the whole value
                raise ValueError
            preset = PlatformPreset(name.value if isinstance(name, PlatformPreset) else name)
        except ValueError:
            allowed = ", ".join(p.value for p in PlatformPreset)
            raise PlatformError(f"unknown platform preset {short_repr(name)}; allowed: {allowed}") from None
        ref = resources.files("pnmpc") / "presets" / f"{preset.value}.yaml"
        return cls.from_yaml_text(ref.read_text(), source=f"preset:{preset.value}")

    @classmethod
    def from_yaml(cls, path: str | Path) -> "Platform":
        """Load and validate a platform file (format in ``CONVENTIONS.md``).

        The file must be a regular file of at most 1 MiB of UTF-8 text
        (:func:`pnmpc._yaml_io.read_text_file`); anything else raises
        :class:`PlatformError`.
        """
        path = Path(path)
        text = read_text_file(path, PlatformError, "platform file")
        return cls.from_yaml_text(text, source=str(path))

    @classmethod
    def from_yaml_text(cls, text: str | bytes, source: str = "<string>") -> "Platform":
        """Parse YAML text (safe loader, bounded: :func:`pnmpc._yaml_io.load_yaml`) and validate it.

        ``text`` may also be UTF-8 ``bytes``.  Every failure is a :class:`PlatformError`.
        """
        data = parse_yaml(text, source, PlatformError)
        return cls.from_dict(data, source=source)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> "Platform":
        """Validate a mapping with the platform file's keys."""
        return _PlatformParser(source).parse(data)

    @classmethod
    def from_spec(cls, spec: "str | Path | Platform") -> "Platform":
        """A preset name, a platform file path, or an existing platform."""
        if isinstance(spec, Platform):
            return spec
        if isinstance(spec, PlatformPreset):
            return cls.preset(spec)
        text = str(spec)
        if text in {p.value for p in PlatformPreset}:
            return cls.preset(text)
        if not is_file(text) and not _exists(text):
            allowed = ", ".join(p.value for p in PlatformPreset)
            raise PlatformError(
                f"{_path_text(text)}: no such platform file, and not a preset (presets: {allowed})"
            )
        return cls.from_yaml(text)

    # ------------------------------------------------------------ basic sizes
    @property
    def n_rotors(self) -> int:
        """Number of rotors ``n``."""
        return len(self.rotors)

    @property
    def weight(self) -> float:
        """``m g``, in N."""
        return self.mass * self.gravity

    # ------------------------------------------------------------ per-rotor arrays
    def _per_rotor(self, attr: str) -> np.ndarray:
        return np.array([getattr(r.propeller, attr) for r in self.rotors])

    @property
    def thrust_coefficients(self) -> np.ndarray:
        """``c_f`` per rotor, N/(rad/s)^2, shape (n,)."""
        return self._per_rotor("thrust_coefficient")

    @property
    def drag_coefficients(self) -> np.ndarray:
        """``c_tau`` per rotor, N m/(rad/s)^2, shape (n,)."""
        return self._per_rotor("drag_coefficient")

    @property
    def rotor_inertias(self) -> np.ndarray:
        """``J_r`` per rotor, kg m^2, shape (n,)."""
        return self._per_rotor("rotor_inertia")

    @property
    def speed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Admissible rotor speeds ``(w_min, w_upper)``, rad/s, each shape (n,)."""
        return self._per_rotor("speed_min"), self._per_rotor("speed_upper")

    @property
    def torque_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor torque limits ``(tau_min, tau_max)``, N m, each shape (n,)."""
        return self._per_rotor("torque_min"), self._per_rotor("torque_max")

    @property
    def spins(self) -> np.ndarray:
        """Spin direction ``s_i`` per rotor, shape (n,)."""
        return np.array([r.spin for r in self.rotors], dtype=float)

    # ------------------------------------------------------------ allocation
    def allocation_matrix(self) -> np.ndarray:
        """Force/moment allocation matrix ``G``, shape (6, n).

        ``G[0:3, i] = a_i`` and ``G[3:6, i] = r_i x a_i - s_i kappa_i a_i``
        (the reaction moment of the propeller drag).
        """
        cols = []
        for r in self.rotors:
            moment = np.cross(r.position, r.axis) - r.spin * r.propeller.kappa * r.axis
            cols.append(np.concatenate([r.axis, moment]))
        return np.array(cols).T

    def allocation_rank(self, tol: float = 1e-9) -> int:
        """``rank(G)``: 4 for collinear quadrotors, up to 6 for tilted rotors."""
        return int(np.linalg.matrix_rank(self.allocation_matrix(), tol=tol))

    # ------------------------------------------------------------ thrust limits
    @property
    def thrust_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(gamma_min, gamma_max)`` from the speed limits (eq. 8), N, each (n,)."""
        return self._per_rotor("thrust_min"), self._per_rotor("thrust_max")

    def hover_thrusts(self) -> np.ndarray:
        """Propeller forces that hold a level hover, N, shape (n,).

        The minimum-norm forces with ``G gamma = [0, 0, m g, 0, 0, 0]`` inside
        the thrust limits.

        Raises
        ------
        PlatformError
            If no forces within the limits produce the hover wrench.
        """
        return self._hover_thrusts.copy()

    @cached_property
    def _hover_thrusts(self) -> np.ndarray:
        return _hover_thrusts(self)

    def thrust_to_weight(self) -> float:
        """Largest vertical force at level attitude over the weight.

        Computed as a linear programme over the thrust box, with zero moment,
        so it is meaningful for tilted rotors too.
        """
        return _max_vertical_force(self) / self.weight

    # ------------------------------------------------------------ motor model
    def speed_from_thrust(self, gamma: np.ndarray) -> np.ndarray:
        """Rotor speeds ``w = sqrt(f / c_f)``, rad/s, shape (n,)."""
        return np.sqrt(np.maximum(np.asarray(gamma, float), 0.0) / self.thrust_coefficients)

    def motor_time_constants(self, gamma: np.ndarray) -> np.ndarray:
        """Time constants of the rotor speeds at forces ``gamma``, s, shape (n,).

        ``J_r / (2 c_tau w)``: ``J_r w_dot = tau - c_tau w^2`` linearised at
        ``w``, torque held.  Slowest at low speed, fastest at ``speed_max``.
        """
        return self.rotor_inertias / (2.0 * self.drag_coefficients * self.speed_from_thrust(gamma))

    def thrust_from_speed(self, w: np.ndarray) -> np.ndarray:
        """Propeller forces ``f = c_f w^2``, N, shape (n,)."""
        return self.thrust_coefficients * np.asarray(w, float) ** 2

    # ------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """SHA-256 of every parameter that changes the model (hex string)."""
        return self._fingerprint

    @cached_property
    def _fingerprint(self) -> str:
        h = hashlib.sha256()
        h.update(self.name.encode())
        for arr in (
            [self.mass, self.gravity],
            self.inertia.ravel(),
            self.sensor.position,
            self.sensor.rotation.ravel(),
            [self.sensor.fov_half_angle],
        ):
            h.update(np.asarray(arr, float).tobytes())
        for r in self.rotors:
            p = r.propeller
            h.update(np.concatenate([r.position, r.axis, [r.spin]]).tobytes())
            h.update(np.array([getattr(p, f.name) for f in fields(p)], float).tobytes())
        return h.hexdigest()

    def __hash__(self) -> int:  # numpy fields make the generated hash fail
        return hash(self.fingerprint())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Platform) and self.fingerprint() == other.fingerprint()

    def describe(self) -> str:
        """Human-readable summary, as printed by ``pnmpc platform show``."""
        from ._describe import describe_platform

        return describe_platform(self)


# --------------------------------------------------------------------------- YAML


# The loader (yaml.SafeLoader with limits, refusing duplicate keys) lives in
# pnmpc._yaml_io; `load_yaml` stays importable from here.


def _exists(text: str) -> bool:
    try:
        return Path(text).exists()
    except (OSError, ValueError):  # a NUL character, or a name too long
        return False


def _path_text(text: str) -> str:
    return text if len(text) <= 200 else text[:100] + "..." + text[-60:]


# --------------------------------------------------------------------------- hover


def _hover_wrench(platform: Platform) -> np.ndarray:
    return np.array([0.0, 0.0, platform.weight, 0.0, 0.0, 0.0])


def _hover_thrusts(platform: Platform) -> np.ndarray:
    from scipy.optimize import lsq_linear

    G = platform.allocation_matrix()
    w = _hover_wrench(platform)
    lo, hi = platform.thrust_bounds
    tol = 1e-7 * platform.weight
    gamma = np.linalg.pinv(G) @ w
    if np.all(gamma >= lo - 1e-12) and np.all(gamma <= hi + 1e-12):
        if np.linalg.norm(G @ gamma - w) <= tol:
            return np.clip(gamma, lo, hi)
    # The minimum-norm solution violates a bound: trade a tiny norm penalty
    # against the exact wrench, inside the box ...
    weight = 1e4
    A = np.vstack([weight * G, np.eye(platform.n_rotors)])
    b = np.concatenate([weight * w, np.zeros(platform.n_rotors)])
    gamma = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-12).x
    # ... then make the wrench exact with the rotors that are not at a bound.
    at_bound = (gamma <= lo + 1e-9) | (gamma >= hi - 1e-9)
    if (~at_bound).any():
        polished = gamma.copy()
        rest = w - G[:, at_bound] @ gamma[at_bound]
        polished[~at_bound] = np.linalg.pinv(G[:, ~at_bound]) @ rest
        if np.all(polished >= lo - 1e-12) and np.all(polished <= hi + 1e-12):
            gamma = np.clip(polished, lo, hi)
    if np.linalg.norm(G @ gamma - w) <= tol:
        return gamma
    from scipy.optimize import linprog

    res = linprog(np.zeros(platform.n_rotors), A_eq=G, b_eq=w, bounds=list(zip(lo, hi)), method="highs")
    if res.success and np.linalg.norm(G @ res.x - w) <= tol:
        return np.clip(res.x, lo, hi)
    raise PlatformError(
        f"{platform.source}: key 'rotors': the platform cannot hover: no propeller forces "
        f"within the thrust limits [{lo.min():.4g}, {hi.max():.4g}] N produce the hover "
        f"wrench (weight {platform.weight:.4g} N, zero moment)"
    )


def _max_vertical_force(platform: Platform) -> float:
    from scipy.optimize import linprog

    G = platform.allocation_matrix()
    lo, hi = platform.thrust_bounds
    # maximise F_z at zero moment and zero lateral force
    res = linprog(
        -G[2],
        A_eq=np.vstack([G[0:2], G[3:6]]),
        b_eq=np.zeros(5),
        bounds=list(zip(lo, hi)),
        method="highs",
    )
    return float(-res.fun) if res.success else float("nan")


# --------------------------------------------------------------------------- parsing

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_TOP_KEYS = {"name", "mass", "inertia", "gravity", "propeller", "rotors", "sensor"}
_REQUIRED_TOP = {"name", "mass", "inertia", "propeller", "rotors", "sensor"}
_PROPELLER_KEYS = {f.name for f in fields(Propeller)}
_ROTOR_KEYS = {"position", "axis", "spin"} | _PROPELLER_KEYS
_SENSOR_KEYS = {"position", "rotation_rpy_deg", "fov_half_angle_deg", "intrinsics"}
_INTRINSICS_KEYS = {f.name for f in fields(CameraIntrinsics)}
_INTRINSICS_BOUNDS = {"width": "image_size", "height": "image_size", "fx": "focal_length", "fy": "focal_length",
                      "cx": "principal_point", "cy": "principal_point"}


class _PlatformParser(KeyedParser):
    """Validates the raw YAML mapping; every error names the file and the key."""

    error = PlatformError

    def vector(self, value: Any, key: str, name: str, length: int = 3) -> np.ndarray:
        """``length`` numbers, each in the range ``name`` of :data:`pnmpc._bounds.BOUNDS`."""
        return np.array(self.quantities(value, key, name, length))

    def parse(self, data: Any) -> Platform:
        if data is None:
            raise self.fail("name", "the platform file is empty")
        top = self.mapping(data, "", _TOP_KEYS, _REQUIRED_TOP)
        name = top["name"]
        if not isinstance(name, str) or not _NAME_RE.match(name) or len(name) > 64:
            raise self.fail(
                "name", f"must be 1 to 64 letters, digits, '_' and '-' only, got {short_repr(name)}"
            )
        mass = self.quantity(top["mass"], "mass")
        inertia = self.inertia(top["inertia"])
        gravity = self.quantity(top.get("gravity", DEFAULT_GRAVITY), "gravity")
        defaults = self.mapping(top["propeller"], "propeller", _PROPELLER_KEYS, set())
        rotors_raw = top["rotors"]
        if not isinstance(rotors_raw, Sequence) or isinstance(rotors_raw, (str, bytes)):
            raise self.fail("rotors", "must be a list of rotors")
        count = _bound("rotor_count")
        if len(rotors_raw) < count.lo:
            raise self.fail("rotors", f"needs at least {count.lo} rotors, got {len(rotors_raw)}")
        if len(rotors_raw) > count.hi:
            raise self.fail("rotors", f"at most {count.hi} rotors, got {len(rotors_raw)}")
        rotors = tuple(self.rotor(r, i, defaults) for i, r in enumerate(rotors_raw))
        sensor = self.sensor(top["sensor"])
        platform = Platform(
            name=name,
            mass=mass,
            inertia=inertia,
            gravity=gravity,
            rotors=rotors,
            sensor=sensor,
            source=self.source,
        )
        platform.hover_thrusts()  # raises when the platform cannot hover
        return platform

    def inertia(self, value: Any) -> np.ndarray:
        key = "inertia"
        is_list = isinstance(value, Sequence) and not isinstance(value, (str, bytes))
        if is_list and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            J = np.diag(self.vector(value, key, "inertia"))
        elif is_list and len(value) == 3:
            J = np.array([self.vector(row, f"{key}[{i}]", "inertia") for i, row in enumerate(value)])
        else:
            raise self.fail(key, "must be 3 diagonal values or a 3x3 list of lists, kg m^2")
        if not np.allclose(J, J.T, rtol=1e-9, atol=1e-12):
            raise self.fail(key, "must be symmetric")
        smallest = float(np.min(np.linalg.eigvalsh(J)))
        if smallest <= 0:
            raise self.fail(key, "must be positive definite")
        low = _bound("inertia_eigenvalue")
        if not low.contains(smallest):
            raise self.fail(key, f"its smallest principal moment must be in {low.text()}, got {smallest:.3g}")
        return _readonly(J)

    def rotor(self, value: Any, index: int, defaults: Mapping) -> Rotor:
        key = f"rotors[{index}]"
        raw = self.mapping(value, key, _ROTOR_KEYS, {"position", "axis", "spin"})
        position = self.vector(raw["position"], f"{key}.position", "rotor_position")
        axis = self.vector(raw["axis"], f"{key}.axis", "rotor_axis")
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise self.fail(f"{key}.axis", "must be a non-zero vector")
        spin = raw["spin"]
        if isinstance(spin, bool) or not isinstance(spin, (int, float)) or spin not in (1, -1):
            raise self.fail(f"{key}.spin", f"must be +1 or -1, got {short_repr(spin)}")
        values, origin = {}, {}
        for name in sorted(_PROPELLER_KEYS):
            if name in raw:
                where, v = f"{key}.{name}", raw[name]
            elif name in defaults:
                where, v = f"propeller.{name}", defaults[name]
            else:
                raise self.fail(f"propeller.{name}", f"missing (not in 'propeller' nor in {key})")
            values[name] = self.quantity(v, where, name)
            origin[name] = where
        if values["speed_min"] >= values["speed_max"]:
            raise self.fail(
                origin["speed_min"],
                f"speed_min ({values['speed_min']}) must be < speed_max ({values['speed_max']}), rad/s",
            )
        if values["torque_min"] >= values["torque_max"]:
            raise self.fail(
                origin["torque_min"],
                f"torque_min ({values['torque_min']}) must be < torque_max ({values['torque_max']}), N m",
            )
        prop = Propeller(**values)
        if prop.speed_upper <= prop.speed_min:
            raise self.fail(
                f"{key}.torque_max",
                f"torque_max {prop.torque_max} N m cannot hold the rotor above speed_min "
                f"({prop.speed_min} rad/s) against its drag",
            )
        if not prop.thrust_max > prop.thrust_min:  # equal once rounded: no thrust range to allocate in
            raise self.fail(
                origin["speed_max"],
                f"the thrust range c_f [speed_min^2, speed_max^2] = [{prop.thrust_min:.6g}, {prop.thrust_max:.6g}] N "
                "is empty; widen the speed range",
            )
        return Rotor(
            position=_readonly(position),
            axis=_readonly(axis / norm),
            spin=int(spin),
            propeller=prop,
        )

    def sensor(self, value: Any) -> Sensor:
        raw = self.mapping(value, "sensor", _SENSOR_KEYS, {"position", "rotation_rpy_deg", "fov_half_angle_deg"})
        position = self.vector(raw["position"], "sensor.position", "sensor_position")
        rpy = np.radians(self.vector(raw["rotation_rpy_deg"], "sensor.rotation_rpy_deg", "sensor_rotation_deg"))
        alpha_deg = self.quantity(raw["fov_half_angle_deg"], "sensor.fov_half_angle_deg", "fov_half_angle_deg")
        intrinsics = None
        if raw.get("intrinsics") is not None:
            k = self.mapping(raw["intrinsics"], "sensor.intrinsics", _INTRINSICS_KEYS, _INTRINSICS_KEYS)
            vals = {n: self.quantity(k[n], f"sensor.intrinsics.{n}", _INTRINSICS_BOUNDS[n]) for n in _INTRINSICS_KEYS}
            for n in ("width", "height"):
                if vals[n] != int(vals[n]):
                    raise self.fail(f"sensor.intrinsics.{n}", f"must be a whole number of pixels, got {vals[n]}")
            intrinsics = CameraIntrinsics(
                width=int(vals["width"]),
                height=int(vals["height"]),
                fx=vals["fx"],
                fy=vals["fy"],
                cx=vals["cx"],
                cy=vals["cy"],
            )
        return Sensor(
            position=_readonly(position),
            rotation=_readonly(rotation_zyx(*rpy)),
            fov_half_angle=math.radians(alpha_deg),
            intrinsics=intrinsics,
        )
