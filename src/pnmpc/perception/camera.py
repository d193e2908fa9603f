"""Pinhole virtual camera with frame rate, latency, dropout and AprilTag-like noise.

Frames (see ``docs/formats.md``): world W (z up), body B (FLU), sensor S fixed in
B with orientation ``R_BS`` and origin ``r_S`` (in B). The camera image uses the
usual computer-vision convention *in S*: x_S to the image right, y_S down the
image, z_S along the optical axis, so a point ``M_S = [X, Y, Z]`` projects to
``u = fx X / Z + cx`` and ``v = fy Y / Z + cy``.

The camera is a sampled sensor driven by the caller's clock: call
:meth:`VirtualCamera.poll` every control step with the current *true* pose and
feature positions; it captures at the first poll at or after each capture
instant ``k / rate_hz`` and hands the measurement back ``latency_s`` later.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pnmpc._bounds import FINITE, POSITIVE, FieldValueError, check_number, vector3
from pnmpc.errors import CameraConfigError, CameraTimeError, short_repr
from pnmpc.platform import CameraIntrinsics

__all__ = [
    "CameraConfigError",
    "CameraIntrinsics",
    "CameraMeasurement",
    "CameraTimeError",
    "VirtualCamera",
]

# Tolerance on times: callers usually build t = i * dt, which lands a few ulps
# before the exact capture instant k / rate; without slack a capture would slip
# by a whole control step.
_TIME_EPS = 1e-9
_ROTATION_TOL = 1e-6


def _positive_finite(name: str, value: float) -> float:
    x, reason = check_number(value, POSITIVE)
    if reason is not None:
        raise CameraConfigError(f"{name} {reason}, got {short_repr(value)}", field=name, reason=reason)
    return x  # type: ignore[return-value]


def _vector3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        return np.array(vector3(value, FINITE, name), dtype=float)
    except FieldValueError as exc:
        raise CameraConfigError(f"{exc.field}: {exc.reason}", field=exc.field, reason=exc.reason) from None


def _rotation(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise CameraConfigError(f"{name} must be a finite 3x3 matrix, got shape {arr.shape}")
    if np.max(np.abs(arr.T @ arr - np.eye(3))) > _ROTATION_TOL or np.linalg.det(arr) <= 0.0:
        raise CameraConfigError(f"{name} must be a rotation matrix (orthonormal, det = +1)")
    return arr


@dataclass(frozen=True, eq=False)
class CameraMeasurement:
    """One detection of one feature, as delivered by :meth:`VirtualCamera.poll`.

    Attributes
    ----------
    capture_time : float
        Time of the exposure, s (the poll time at which it was taken).
    delivery_time : float
        ``capture_time + latency_s``, s. The measurement is returned by the
        first poll with ``t >= delivery_time``.
    position_S : ndarray, shape (3,)
        Measured (noisy) feature position in the camera frame S, m.
    p_WB : ndarray, shape (3,)
        Vehicle position in W at capture time, m.
    R_WB : ndarray, shape (3, 3)
        Vehicle attitude at capture time.
    uv : ndarray, shape (2,)
        Measured (noisy) pixel coordinates, px.
    feature_index : int
        Row of the feature in the ``M_W`` array given to :meth:`VirtualCamera.poll`.
    """

    capture_time: float
    delivery_time: float
    position_S: NDArray[np.float64]
    p_WB: NDArray[np.float64]
    R_WB: NDArray[np.float64]
    uv: NDArray[np.float64]
    feature_index: int = 0


class VirtualCamera:
    """Sampled pinhole camera mounted on the vehicle.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        Image size and pinhole parameters. Any object with the attributes
        ``width, height, fx, fy, cx, cy`` is accepted and converted.
    R_BS : array_like, shape (3, 3)
        Orientation of the sensor frame S in the body frame B.
    r_S : array_like, shape (3,)
        Position of the sensor origin in B, m.
    rate_hz : float, default 60.0
        Frame rate, Hz, > 0. Captures are due at ``k / rate_hz``.
    latency_s : float, default 0.0
        Delay between capture and delivery, s, >= 0.
    pixel_noise_px : float, default 0.0
        Standard deviation of the Gaussian noise on each pixel coordinate, px, >= 0.
    dropout_probability : float, default 0.0
        Probability that a capture of a visible feature is lost, in [0, 1).
    tag_size_m : float, default 0.1
        Side of the (AprilTag-like) marker, m, > 0. Depth is estimated from
        the apparent tag size, so its noise scales as ``Z**2 / (fx * tag_size_m)``.
    rng : numpy.random.Generator, optional
        Source of noise and dropouts; a fresh unseeded generator if omitted.

    Raises
    ------
    CameraConfigError
        If an argument is outside its allowed range.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        R_BS: ArrayLike,
        r_S: ArrayLike,
        rate_hz: float = 60.0,
        latency_s: float = 0.0,
        pixel_noise_px: float = 0.0,
        dropout_probability: float = 0.0,
        tag_size_m: float = 0.1,
        rng: np.random.Generator | None = None,
    ) -> None:
        self._intrinsics = self._as_intrinsics(intrinsics)
        self._R_BS = _rotation("R_BS", R_BS)
        self._r_S = _vector3("r_S", r_S)
        self._rate_hz = _positive_finite("rate_hz", rate_hz)
        latency_s = float(latency_s)
        if not math.isfinite(latency_s) or latency_s < 0.0:
            raise CameraConfigError(f"latency_s must be a finite number >= 0 s, got {latency_s!r}")
        self._latency_s = latency_s
        pixel_noise_px = float(pixel_noise_px)
        if not math.isfinite(pixel_noise_px) or pixel_noise_px < 0.0:
            raise CameraConfigError(f"pixel_noise_px must be a finite number >= 0 px, got {pixel_noise_px!r}")
        self._pixel_noise_px = pixel_noise_px
        dropout_probability = float(dropout_probability)
        if not (0.0 <= dropout_probability < 1.0):
            raise CameraConfigError(f"dropout_probability must be in [0, 1), got {dropout_probability!r}")
        self._dropout_probability = dropout_probability
        self._tag_size_m = _positive_finite("tag_size_m", tag_size_m)
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise CameraConfigError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng if rng is not None else np.random.default_rng()
        self.reset()

    @staticmethod
    def _as_intrinsics(value: object) -> CameraIntrinsics:
        if not isinstance(value, CameraIntrinsics):
            raise CameraConfigError(f"intrinsics must be a pnmpc.CameraIntrinsics, got {type(value).__name__}")
        return value

    # ------------------------------------------------------------------ properties
    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics."""
        return self._intrinsics

    @property
    def R_BS(self) -> NDArray[np.float64]:
        """Sensor orientation in B, (3, 3) (a copy)."""
        return self._R_BS.copy()

    @property
    def r_S(self) -> NDArray[np.float64]:
        """Sensor origin in B, (3,), m (a copy)."""
        return self._r_S.copy()

    @property
    def rate_hz(self) -> float:
        """Frame rate, Hz."""
        return self._rate_hz

    @property
    def latency_s(self) -> float:
        """Capture-to-delivery delay, s."""
        return self._latency_s

    @property
    def pixel_noise_px(self) -> float:
        """Pixel noise standard deviation, px."""
        return self._pixel_noise_px

    @property
    def dropout_probability(self) -> float:
        """Probability of losing a capture."""
        return self._dropout_probability

    @property
    def tag_size_m(self) -> float:
        """Marker side length, m."""
        return self._tag_size_m

    # ------------------------------------------------------------------ geometry
    def to_camera_frame(self, p_WB: ArrayLike, R_WB: ArrayLike, M_W: ArrayLike) -> NDArray[np.float64]:
        """Express world points in the camera frame.

        Parameters
        ----------
        p_WB : array_like, shape (3,)
            Vehicle position in W, m.
        R_WB : array_like, shape (3, 3)
            Vehicle attitude.
        M_W : array_like, shape (3,) or (P, 3)
            Points in W, m.

        Returns
        -------
        ndarray, shape like ``M_W``
            ``M_S = R_BS^T (R_WB^T (M_W - p_WB) - r_S)``, m.
        """
        p_WB = np.asarray(p_WB, dtype=float)
        R_WB = np.asarray(R_WB, dtype=float)
        M_W = np.asarray(M_W, dtype=float)
        # Row-vector form: (R_BS^T R_WB^T d)^T = d^T R_WB R_BS.
        return ((M_W - p_WB) @ R_WB - self._r_S) @ self._R_BS

    def _pixel(self, M_S: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
        k = self._intrinsics
        Z = M_S[2]
        if Z <= 0.0:
            return np.full(2, np.nan), False
        u = k.fx * M_S[0] / Z + k.cx
        v = k.fy * M_S[1] / Z + k.cy
        visible = bool(0.0 <= u < k.width and 0.0 <= v < k.height)
        return np.array([u, v]), visible

    def project(self, p_WB: ArrayLike, R_WB: ArrayLike, M_W: ArrayLike) -> tuple[NDArray[np.float64], float, bool]:
        """Noise-free pinhole projection of one world point.

        Parameters
        ----------
        p_WB : array_like, shape (3,)
            Vehicle position in W, m.
        R_WB : array_like, shape (3, 3)
            Vehicle attitude.
        M_W : array_like, shape (3,)
            Point in W, m.

        Returns
        -------
        uv : ndarray, shape (2,)
            Pixel coordinates, px; NaN when the point is not in front of the
            camera (``Z <= 0``), where the projection has no physical meaning.
        depth : float
            ``Z``, the coordinate along the optical axis, m.
        visible : bool
            ``Z > 0`` and ``0 <= u < width`` and ``0 <= v < height``.
        """
        M_S = self.to_camera_frame(p_WB, R_WB, M_W)
        if M_S.shape != (3,):
            raise ValueError(f"M_W must have shape (3,), got {np.shape(M_W)}")
        uv, visible = self._pixel(M_S)
        return uv, float(M_S[2]), visible

    # ------------------------------------------------------------------ noise model
    def depth_noise_std(self, Z: float) -> float:
        """Standard deviation of the depth noise, m.

        The tag spans ``fx * tag_size_m / Z`` pixels, so a pixel error ``sigma``
        on its apparent size gives ``sigma_Z = Z**2 * sigma / (fx * tag_size_m)``.

        Parameters
        ----------
        Z : float
            Depth along the optical axis, m (not checked; only its square enters).
        """
        return float(Z) ** 2 * self._pixel_noise_px / (self._intrinsics.fx * self._tag_size_m)

    def measurement_covariance_S(self, Z: float, uv: ArrayLike | None = None) -> NDArray[np.float64]:
        """Covariance of a measured point in the camera frame, m^2.

        The measured point is ``[x_n' Z', y_n' Z', Z']`` with
        ``x_n' = x_n + n_u / fx``, ``y_n' = y_n + n_v / fy``, ``Z' = Z + n_Z``
        and independent ``n_u, n_v ~ N(0, sigma^2)``, ``n_Z ~ N(0, sigma_Z^2)``.
        Its covariance is exact (not linearised), including the product term
        ``n_u n_Z / fx``::

            X: Z^2 s^2/fx^2 + x_n^2 sZ^2 + s^2 sZ^2/fx^2
            cov(X, Y) = x_n y_n sZ^2,  cov(X, Z) = x_n sZ^2,  var(Z) = sZ^2

        Parameters
        ----------
        Z : float
            Depth along the optical axis, m.
        uv : array_like, shape (2,), optional
            Pixel of the point, px; the principal point (an on-axis point) if
            omitted. Off-axis points couple lateral and depth errors.

        Returns
        -------
        ndarray, shape (3, 3)
            Covariance in S, m^2. Zero when ``pixel_noise_px == 0``.
        """
        k = self._intrinsics
        Z = float(Z)
        if uv is None:
            x_n = y_n = 0.0
        else:
            uv = np.asarray(uv, dtype=float)
            if uv.shape != (2,):
                raise ValueError(f"uv must have shape (2,), got {uv.shape}")
            x_n = (uv[0] - k.cx) / k.fx
            y_n = (uv[1] - k.cy) / k.fy
        s2 = self._pixel_noise_px**2
        sz2 = self.depth_noise_std(Z) ** 2
        J = np.array([[Z / k.fx, 0.0, x_n], [0.0, Z / k.fy, y_n], [0.0, 0.0, 1.0]])
        cov = J @ np.diag([s2, s2, sz2]) @ J.T
        cov[0, 0] += s2 * sz2 / k.fx**2
        cov[1, 1] += s2 * sz2 / k.fy**2
        return cov

    def measurement_to_world(self, meas: CameraMeasurement) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Express a measurement in W with the vehicle pose stored at capture time.

        The vehicle pose is treated as exact; only the camera noise enters the
        covariance, evaluated at the measured depth and pixel (the true ones are
        unknown). Because the depth variance grows as ``Z**4``, a filter fed
        with it weights readings that happen to be near slightly more, biasing
        the fused depth by about ``-4 sigma_Z**2 / Z`` per reading (1 cm for a
        0.1 m tag at 2 m with 0.5 px noise), well below one reading's sigma.

        Parameters
        ----------
        meas : CameraMeasurement
            A measurement returned by :meth:`poll` of this camera.

        Returns
        -------
        M_W : ndarray, shape (3,)
            Feature position in W, m.
        cov_W : ndarray, shape (3, 3)
            Its covariance in W, m^2.
        """
        R_WS = meas.R_WB @ self._R_BS
        M_W = meas.p_WB + meas.R_WB @ self._r_S + R_WS @ meas.position_S
        cov_S = self.measurement_covariance_S(meas.position_S[2], meas.uv)
        cov_W = R_WS @ cov_S @ R_WS.T
        return M_W, 0.5 * (cov_W + cov_W.T)

    # ------------------------------------------------------------------ timing
    def reset(self) -> None:
        """Forget pending measurements and restart the capture clock at t = 0."""
        self._next_capture_index = 0
        self._last_poll_time: float | None = None
        self._pending: deque[CameraMeasurement] = deque()

    def _measure(
        self,
        t: float,
        p_WB: NDArray[np.float64],
        R_WB: NDArray[np.float64],
        M_S: NDArray[np.float64],
        index: int,
    ) -> CameraMeasurement | None:
        uv, visible = self._pixel(M_S)
        if not visible:
            return None
        # Draw the dropout only when it can happen so that a noise-only camera
        # consumes the same random stream regardless of this option.
        if self._dropout_probability > 0.0 and self._rng.random() < self._dropout_probability:
            return None
        Z = M_S[2]
        if self._pixel_noise_px > 0.0:
            n = self._rng.standard_normal(3)
            uv = uv + self._pixel_noise_px * n[:2]
            Z = Z + self.depth_noise_std(Z) * n[2]
        k = self._intrinsics
        position_S = np.array([(uv[0] - k.cx) / k.fx * Z, (uv[1] - k.cy) / k.fy * Z, Z])
        return CameraMeasurement(
            capture_time=t,
            delivery_time=t + self._latency_s,
            position_S=position_S,
            p_WB=p_WB.copy(),
            R_WB=R_WB.copy(),
            uv=uv,
            feature_index=index,
        )

    def capture_due(self, t: float) -> bool:
        """Whether :meth:`poll` at time ``t`` would capture a frame (no side effect).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        bool
            True when a capture instant ``k / rate_hz`` is due at ``t`` (within 1 ns).
        """
        return t >= self._next_capture_index / self._rate_hz - _TIME_EPS

    def poll(self, t: float, p_WB: ArrayLike, R_WB: ArrayLike, M_W: ArrayLike) -> list[CameraMeasurement]:
        """Advance the camera to time ``t`` and collect delivered measurements.

        If a capture instant ``k / rate_hz`` is due (``t >= k / rate_hz``), one
        frame is captured *now*, with the given pose and feature positions, and
        the capture clock skips to the next instant after ``t`` (a caller that
        polls slower than the frame rate gets one frame per poll, not a burst).
        Features outside the image, or dropped, give no measurement.

        Parameters
        ----------
        t : float
            Current time, s; must not decrease between calls.
        p_WB : array_like, shape (3,)
            True vehicle position in W at ``t``, m.
        R_WB : array_like, shape (3, 3)
            True vehicle attitude at ``t``.
        M_W : array_like, shape (3,) or (P, 3)
            True feature position(s) in W at ``t``, m.

        Returns
        -------
        list of CameraMeasurement
            Measurements whose ``delivery_time <= t``, oldest first.

        Raises
        ------
        CameraTimeError
            If ``t`` is earlier than the previous poll.
        """
        t = float(t)
        if self._last_poll_time is not None and t < self._last_poll_time - _TIME_EPS:
            raise CameraTimeError(f"poll time must not decrease: got t={t!r} after t={self._last_poll_time!r}")
        self._last_poll_time = t
        if self.capture_due(t):
            p_WB = np.asarray(p_WB, dtype=float)
            R_WB = np.asarray(R_WB, dtype=float)
            M_W = np.asarray(M_W, dtype=float)
            if p_WB.shape != (3,) or R_WB.shape != (3, 3):
                raise ValueError(f"p_WB must have shape (3,) and R_WB (3, 3), got {p_WB.shape} and {R_WB.shape}")
            if M_W.ndim not in (1, 2) or M_W.shape[-1] != 3:
                raise ValueError(f"M_W must have shape (3,) or (P, 3), got {M_W.shape}")
            M_S_all = np.atleast_2d(self.to_camera_frame(p_WB, R_WB, M_W))
            for index, M_S in enumerate(M_S_all):
                meas = self._measure(t, p_WB, R_WB, M_S, index)
                if meas is not None:
                    self._pending.append(meas)
            self._next_capture_index = math.floor((t + _TIME_EPS) * self._rate_hz) + 1
        # Latency is constant, so the pending queue is already in delivery order.
        delivered: list[CameraMeasurement] = []
        while self._pending and self._pending[0].delivery_time <= t + _TIME_EPS:
            delivered.append(self._pending.popleft())
        return delivered
