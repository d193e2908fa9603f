"""Analytic feature motions: ground truth for the camera and the predictor.

Each motion is a small frozen dataclass whose :meth:`Motion.state` returns the
feature's world-frame ``[M, M_dot]`` with the velocity as the exact time
derivative of the position (the controller's perception dynamics and the tests
rely on this). :func:`motion_from_spec` builds one from a scenario-file entry.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from enum import Enum
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pnmpc._bounds import BOUNDS, FINITE, FieldValueError
from pnmpc._fields import FieldSpec, check_fields, check_value, quantity, record
from pnmpc.errors import MotionConfigError, ScenarioError, short_repr

__all__ = [
    "DEFAULT_RAMP_TIME_S",
    "BackAndForthMotion",
    "CircleMotion",
    "FigureEightMotion",
    "Motion",
    "MotionConfigError",
    "MotionType",
    "StaticMotion",
    "motion_from_spec",
]

#: Duration of the speed ramp of :class:`BackAndForthMotion` when none is given, s.
DEFAULT_RAMP_TIME_S = 20.0


class MotionType(Enum):
    """Feature motion kinds, by their scenario-file name."""

    STATIC = "static"
    BACK_AND_FORTH = "back_and_forth"
    CIRCLE = "circle"
    FIGURE_EIGHT = "figure_eight"


Vec3 = tuple[float, float, float]


def _times(t: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"t must be a scalar or 1-D array of times, got shape {arr.shape}")
    return np.atleast_1d(arr), arr.ndim == 0


def _pack(pos: NDArray[np.float64], vel: NDArray[np.float64], scalar: bool) -> NDArray[np.float64]:
    out = np.hstack([pos, vel])
    return out[0] if scalar else out


class Motion(ABC):
    """A feature trajectory in the world frame."""

    motion_type: ClassVar[MotionType]

    @abstractmethod
    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature ``[M, M_dot]`` at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s.

        Returns
        -------
        ndarray, shape (6,) for a scalar ``t``, else (K, 6)
            Position (m) and velocity (m/s) in W.
        """

    def position_at(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature position ``M`` at time(s) ``t``, shape (3,) or (K, 3), m.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s (as :meth:`state`).
        """
        return self.state(t)[..., 0:3]


@record
class StaticMotion(Motion):
    """A feature at rest.

    Parameters
    ----------
    position : array_like, shape (3,)
        Position in W, m.
    """

    position: Vec3 = quantity("features.position", length=3)
    motion_type: ClassVar[MotionType] = MotionType.STATIC

    def __post_init__(self) -> None:
        check_fields(self, error=MotionConfigError)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature ``[M, M_dot]`` at time(s) ``t``: shape (6,) for a scalar ``t``, else (K, 6), m and m/s in W.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s (only its shape matters); ValueError if ``t`` has more than one dimension.
        """
        ts, scalar = _times(t)
        pos = np.broadcast_to(np.asarray(self.position), (ts.size, 3))
        return _pack(pos, np.zeros((ts.size, 3)), scalar)


@record
class BackAndForthMotion(Motion):
    """Back-and-forth along a segment with a speed that ramps up in time.

    The distance from ``start`` is ``s = L (1 - cos(phase)) / 2`` so the
    feature slows down smoothly at both ends (finite acceleration at the
    turn-arounds). The phase rate is ``2 v(t) / L``, which makes the peak
    speed of each stroke, reached mid-segment, equal to ``v(t)``; ``v`` ramps
    linearly from ``speed_start_mps`` at ``t = 0`` to ``speed_end_mps`` at
    ``t = ramp_time_s`` and stays there (for ``t < 0`` it is ``v(0)``; a zero
    ramp means ``speed_end_mps`` throughout). The phase is the exact integral
    of its rate, so the velocity ``sin(phase) v(t) e`` is the exact derivative
    of the position. The velocity is C^1 except at ``t = ramp_time_s``, where
    the acceleration jumps by ``sin(phase) (v1 - v0) / ramp_time_s``.

    Parameters
    ----------
    start, end : array_like, shape (3,)
        Segment end points in W, m; distinct. The motion starts at ``start``.
    speed_start_mps, speed_end_mps : float
        Peak stroke speed at the start and after the ramp, m/s, > 0.
    ramp_time_s : float, optional
        Duration of the ramp, s, >= 0; :data:`DEFAULT_RAMP_TIME_S` if None.
    """

    start: Vec3 = quantity("features.start", length=3)
    end: Vec3 = quantity("features.end", length=3)
    speed_start_mps: float = quantity("features.speed_start_mps")
    speed_end_mps: float = quantity("features.speed_end_mps")
    ramp_time_s: float | None = quantity("features.ramp_time_s", default=None, optional=True)
    motion_type: ClassVar[MotionType] = MotionType.BACK_AND_FORTH

    def __post_init__(self) -> None:
        if self.ramp_time_s is None:
            object.__setattr__(self, "ramp_time_s", DEFAULT_RAMP_TIME_S)
        check_fields(self, error=MotionConfigError)
        if math.dist(self.start, self.end) <= 1e-9:
            raise MotionConfigError(f"'start' and 'end' must differ, both are {list(self.start)}", field="end")

    @property
    def length_m(self) -> float:
        """Segment length ``L``, m."""
        return math.dist(self.start, self.end)

    @property
    def direction(self) -> NDArray[np.float64]:
        """Unit vector from ``start`` to ``end``, shape (3,)."""
        return (np.asarray(self.end) - np.asarray(self.start)) / self.length_m

    def speed_envelope(self, t: ArrayLike) -> NDArray[np.float64]:
        """Ramped peak speed ``v(t)``, m/s, same shape as ``t``.

        Parameters
        ----------
        t : float or array_like
            Time, s; clipped to ``[0, ramp_time_s]`` (``v(0)`` before 0, ``speed_end_mps`` after the ramp).
        """
        t = np.asarray(t, dtype=float)
        T = float(self.ramp_time_s)  # type: ignore[arg-type]  # set in __post_init__
        v0, v1 = self.speed_start_mps, self.speed_end_mps
        if T == 0.0:
            return np.full_like(t, v1)
        # The fraction first: (v1 - v0) * t would underflow for a denormal T.
        return v0 + (v1 - v0) * (np.clip(t, 0.0, T) / T)

    def _distance_integral(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        # Integral of v from 0 to t, piecewise: constant v0 before 0, linear
        # ramp, constant v1 after T.
        T = float(self.ramp_time_s)  # type: ignore[arg-type]
        v0, v1 = self.speed_start_mps, self.speed_end_mps
        if T == 0.0:
            return v1 * t
        tc = np.clip(t, 0.0, T)
        ramp_part = v0 * tc + 0.5 * (v1 - v0) * tc * (tc / T)
        return np.where(t < 0.0, v0 * t, ramp_part + v1 * np.maximum(t - T, 0.0))

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature ``[M, M_dot]`` at time(s) ``t``: shape (6,) for a scalar ``t``, else (K, 6), m and m/s in W.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s; ValueError if ``t`` has more than one dimension.
        """
        ts, scalar = _times(t)
        L = self.length_m
        phase = 2.0 / L * self._distance_integral(ts)
        s = 0.5 * L * (1.0 - np.cos(phase))
        s_dot = np.sin(phase) * self.speed_envelope(ts)
        e = self.direction
        pos = np.asarray(self.start) + s[:, None] * e
        vel = s_dot[:, None] * e
        return _pack(pos, vel, scalar)


@record
class CircleMotion(Motion):
    """Counter-clockwise (seen from +z) circle in a horizontal plane.

    ``M = center + radius [cos(w t + phase0), sin(w t + phase0), 0]`` with
    ``w = speed_mps / radius``.

    Parameters
    ----------
    center : array_like, shape (3,)
        Centre in W, m; its z is the height of the circle.
    radius : float
        Radius, m, > 0.
    speed_mps : float
        Tangential speed, m/s, > 0.
    phase0 : float, default 0.0
        Angle at ``t = 0`` from +x_W, rad.
    """

    center: Vec3 = quantity("features.center", length=3)
    radius: float = quantity("features.radius")
    speed_mps: float = quantity("features.speed_mps")
    phase0: float = quantity(FINITE, default=0.0)  # rad
    motion_type: ClassVar[MotionType] = MotionType.CIRCLE

    def __post_init__(self) -> None:
        check_fields(self, error=MotionConfigError)

    @property
    def angular_rate(self) -> float:
        """``w = speed_mps / radius``, rad/s."""
        return self.speed_mps / self.radius

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature ``[M, M_dot]`` at time(s) ``t``: shape (6,) for a scalar ``t``, else (K, 6), m and m/s in W.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s; ValueError if ``t`` has more than one dimension.
        """
        ts, scalar = _times(t)
        w = self.angular_rate
        a = w * ts + self.phase0
        c, s = np.cos(a), np.sin(a)
        zeros = np.zeros_like(ts)
        pos = np.asarray(self.center) + self.radius * np.stack([c, s, zeros], axis=1)
        vel = self.radius * w * np.stack([-s, c, zeros], axis=1)
        return _pack(pos, vel, scalar)


@record
class FigureEightMotion(Motion):
    """Figure eight (Lissajous 1:2) in a horizontal plane.

    ``x = cx + size sin(w t)``, ``y = cy + size/2 sin(2 w t)``, ``z = cz`` with
    ``w = 2 pi / period_s``; it passes through the centre at ``t = 0``.

    Parameters
    ----------
    center : array_like, shape (3,)
        Crossing point in W, m.
    size : float
        Half extent along x, m, > 0 (the half extent along y is ``size / 2``).
    period_s : float
        Time for one full eight, s, > 0.
    """

    center: Vec3 = quantity("features.center", length=3)
    size: float = quantity("features.size")
    period_s: float = quantity("features.period_s")
    motion_type: ClassVar[MotionType] = MotionType.FIGURE_EIGHT

    def __post_init__(self) -> None:
        check_fields(self, error=MotionConfigError)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """Feature ``[M, M_dot]`` at time(s) ``t``: shape (6,) for a scalar ``t``, else (K, 6), m and m/s in W.

        Parameters
        ----------
        t : float or array_like, shape (K,)
            Time, s; ValueError if ``t`` has more than one dimension.
        """
        ts, scalar = _times(t)
        w = 2.0 * math.pi / self.period_s
        zeros = np.zeros_like(ts)
        pos = np.asarray(self.center) + np.stack(
            [self.size * np.sin(w * ts), 0.5 * self.size * np.sin(2.0 * w * ts), zeros], axis=1
        )
        vel = np.stack([self.size * w * np.cos(w * ts), self.size * w * np.cos(2.0 * w * ts), zeros], axis=1)
        return _pack(pos, vel, scalar)


# Scenario keys per motion: (required, optional). The constructor argument of
# each key has the same name except where _build below converts it.
_SPEC_KEYS: dict[MotionType, tuple[tuple[str, ...], tuple[str, ...]]] = {
    MotionType.STATIC: (("position",), ()),
    MotionType.BACK_AND_FORTH: (
        ("start", "end", "speed_start_mps", "speed_end_mps"),
        ("ramp_time_s",),
    ),
    MotionType.CIRCLE: (("center", "radius", "speed_mps"), ("phase_deg",)),
    MotionType.FIGURE_EIGHT: (("center", "size", "period_s"), ()),
}


_PHASE_DEG = FieldSpec(bound=BOUNDS["features.phase_deg"])


def _build(kind: MotionType, spec: Mapping[str, Any]) -> Motion:
    if kind is MotionType.STATIC:
        return StaticMotion(spec["position"])
    if kind is MotionType.BACK_AND_FORTH:
        return BackAndForthMotion(
            spec["start"],
            spec["end"],
            spec["speed_start_mps"],
            spec["speed_end_mps"],
            spec.get("ramp_time_s"),
        )
    if kind is MotionType.CIRCLE:
        phase_deg = _phase_deg(spec.get("phase_deg", 0.0))
        return CircleMotion(spec["center"], spec["radius"], spec["speed_mps"], math.radians(phase_deg))
    return FigureEightMotion(spec["center"], spec["size"], spec["period_s"])


def _phase_deg(value: Any) -> float:
    try:
        return check_value(_PHASE_DEG, value, "phase_deg")
    except FieldValueError as exc:
        raise MotionConfigError(f"phase_deg: {exc.reason}", field="phase_deg", reason=exc.reason) from None


def motion_from_spec(spec: Mapping[str, Any], where: str, key: str | None = None) -> Motion:
    """Build a motion from a scenario-file feature entry.

    Parameters
    ----------
    spec : mapping
        E.g. ``{"motion": "circle", "center": [0, 0, 0], "radius": 1.0,
        "speed_mps": 0.5}``. Keys per motion:

        - ``static``: ``position``
        - ``back_and_forth``: ``start``, ``end``, ``speed_start_mps``,
          ``speed_end_mps``, optional ``ramp_time_s``
        - ``circle``: ``center``, ``radius``, ``speed_mps``, optional ``phase_deg``
        - ``figure_eight``: ``center``, ``size``, ``period_s``
    where : str
        Location used in error messages, e.g. ``"scenario.yaml: features[0]"``.
    key : str, optional
        The entry's key (e.g. ``"features[0]"``, with ``where`` the file): a
        refused value is then reported as ``key 'features[0].radius'``.

    Returns
    -------
    Motion

    Raises
    ------
    ScenarioError
        On an unknown motion type, a missing or unknown key, a vector that is
        not 3 numbers, a non-positive radius/speed/size/period, or
        ``start == end``. The message names ``where``, the key and what is allowed.
    """
    file_where = where
    if key is not None:
        where = f"{where}: {key}"

    def at(name: Any) -> str:  # as every other key of the file is named: key 'features[0].radius'
        shown = short_repr(name)
        return f"{file_where}: key '{key}.{shown.strip(chr(39))}'" if key is not None else f"{where}: key {shown}"

    allowed_types = ", ".join(m.value for m in MotionType)
    if not isinstance(spec, Mapping):
        raise ScenarioError(f"{where}: a feature motion must be a mapping with a 'motion' key, got {short_repr(spec)}")
    if "motion" not in spec:
        raise ScenarioError(f"{at('motion')}: missing (allowed: {allowed_types})")
    raw = spec["motion"]
    try:
        if not isinstance(raw, (MotionType, str)):  # Enum's own error would repr the whole value
            raise ValueError
        kind = raw if isinstance(raw, MotionType) else MotionType(raw)
    except ValueError:
        raise ScenarioError(
            f"{where}: unknown motion type {short_repr(raw)} for key 'motion' (allowed: {allowed_types})"
        ) from None
    required, optional = _SPEC_KEYS[kind]
    allowed_keys = ("motion", *required, *optional)
    unknown = [k for k in spec if k not in allowed_keys]

    if unknown:
        raise ScenarioError(
            f"{at(unknown[0])}: unknown key for motion '{kind.value}' (allowed: {', '.join(allowed_keys)})"
        )
    missing = [k for k in required if k not in spec]
    if missing:
        raise ScenarioError(f"{at(missing[0])}: missing for motion '{kind.value}' (required: {', '.join(required)})")
    try:
        return _build(kind, spec)
    except MotionConfigError as err:
        if err.field is not None:
            if key is None:
                raise ScenarioError(f"{where}: key '{err.field}': {err.reason}") from None
            raise ScenarioError(f"{file_where}: key '{key}.{err.field}': {err.reason}") from None
        raise ScenarioError(f"{where}: {err}") from err
