"""Kalman-filter predictor of one feature's world position and velocity.

The controller needs the feature's ``[M, M_dot]`` at every shooting node of its
horizon, i.e. at *future* times, from camera measurements that arrive late
(latency) and at a lower rate than the control loop. :class:`FeaturePredictor`
is a linear Kalman filter in W with a kinematic (constant-velocity or
constant-acceleration) model; it fuses each measurement at its *capture* time
and extrapolates the posterior on demand, without changing its state.

Timing assumption
-----------------
The filter's posterior lives at the time of the last fused measurement
(:attr:`FeaturePredictor.time`); queries at later times are pure predictions,
so there is no separate "current time" to re-propagate. Measurements normally
arrive in capture order (constant camera latency). A measurement older than the
last fused one (another camera with a longer latency, a late packet) is fused
at its own capture time by rewinding to the stored posterior just before it and
re-fusing the newer measurements of a short history. One older than the whole
history is rejected and counted in :attr:`FeaturePredictor.rejected_count`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pnmpc.errors import PredictorConfigError, PredictorNotInitializedError

__all__ = [
    "FeaturePredictor",
    "MotionModel",
    "PredictorConfigError",
    "PredictorNotInitializedError",
]

# Measurements whose capture times differ by less than this are treated as
# simultaneous, so that float round-off in t = k / rate does not trigger a
# needless rewind.
_TIME_EPS = 1e-12


class MotionModel(Enum):
    """Kinematic model of the feature used by :class:`FeaturePredictor`."""

    #: State ``[M, M_dot]`` (6); white-noise acceleration, q in m^2/s^3.
    CONSTANT_VELOCITY = "constant_velocity"
    #: State ``[M, M_dot, M_ddot]`` (9); white-noise jerk, q in m^2/s^5.
    CONSTANT_ACCELERATION = "constant_acceleration"


@dataclass(frozen=True, eq=False)
class _Fused:
    """A fused measurement and the posterior just before it (for rewinding)."""

    time: float
    z: NDArray[np.float64]
    R: NDArray[np.float64]
    prior_time: float
    prior_x: NDArray[np.float64]
    prior_P: NDArray[np.float64]


#: Distinct intervals whose transition matrices a predictor keeps.
_TRANSITION_CACHE_SIZE = 64


def _order(model: MotionModel) -> int:
    return 2 if model is MotionModel.CONSTANT_VELOCITY else 3


def _transition_1d(order: int, dt: float) -> NDArray[np.float64]:
    if order == 2:
        return np.array([[1.0, dt], [0.0, 1.0]])
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def _process_noise_1d(order: int, dt: float, q: float) -> NDArray[np.float64]:
    # Exact discretisation of a white-noise highest derivative with spectral
    # density q (Bar-Shalom, "Estimation with Applications to Tracking", 6.2/6.3).
    if order == 2:
        return q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return q * np.array(
        [
            [dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
            [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
            [dt**3 / 6.0, dt**2 / 2.0, dt],
        ]
    )


def _positive_definite_3x3(a: NDArray[np.float64]) -> bool:
    """Whether the symmetric ``a`` (3, 3) is certainly positive definite (Sylvester's leading minors).

    Each minor must exceed a bound on its own rounding error (a few hundred
    ulps of ``max|a|`` to its order), so a True answer holds for the exact
    matrix, whose smallest eigenvalue is then positive: it passes the
    semi-definiteness test this stands in for.  False means "undecided".
    """
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    s = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    m2 = a00 * a11 - a01 * a01
    det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    return a00 > 0.0 and m2 > 1e-14 * s * s and det > 1e-13 * s * s * s


class FeaturePredictor:
    """Kalman filter and predictor of one feature in the world frame.

    State ordering is ``[M (3), M_dot (3)]`` or, for the constant-acceleration
    model, ``[M (3), M_dot (3), M_ddot (3)]``; units m, m/s, m/s^2. The three
    axes are independent a priori and coupled only through the measurement
    covariance.

    Parameters
    ----------
    model : MotionModel, default CONSTANT_VELOCITY
        Kinematic model.
    process_noise : float, default 1.0
        Spectral density ``q`` > 0 of the white noise driving the highest
        state derivative: acceleration (m^2/s^3) for CV, jerk (m^2/s^5) for CA.
        A rule of thumb for CV is ``q ~ a_max^2 * T`` for accelerations
        ``a_max`` that persist for ``T`` seconds.
    history_length : int, default 32
        Number of fused measurements kept to re-fuse after an out-of-order
        one (32 is about 0.5 s at 60 Hz), >= 1.
    initial_velocity_std_mps : float, default 1.0
        Prior standard deviation of each velocity component when
        initialising without a velocity, m/s, > 0.
    initial_acceleration_std_mps2 : float, default 2.0
        Prior standard deviation of each acceleration component (CA only), m/s^2, > 0.
    min_measurement_std_m : float, default 1e-4
        Floor added to every measurement's standard deviation, m, >= 0. A
        noise-free camera reports a zero covariance, which would make the
        innovation covariance singular.

    Raises
    ------
    PredictorConfigError
        If an argument is outside its allowed range.
    """

    def __init__(
        self,
        model: MotionModel = MotionModel.CONSTANT_VELOCITY,
        process_noise: float = 1.0,
        *,
        history_length: int = 32,
        initial_velocity_std_mps: float = 1.0,
        initial_acceleration_std_mps2: float = 2.0,
        min_measurement_std_m: float = 1e-4,
    ) -> None:
        if not isinstance(model, MotionModel):
            allowed = ", ".join(m.name for m in MotionModel)
            raise PredictorConfigError(f"model must be a MotionModel ({allowed}), got {model!r}")
        self._model = model
        self._order = _order(model)
        self._n = 3 * self._order
        self._q = self._positive("process_noise", process_noise)
        if isinstance(history_length, bool) or not isinstance(history_length, (int, np.integer)) or history_length < 1:
            raise PredictorConfigError(f"history_length must be an integer >= 1, got {history_length!r}")
        self._history_length = int(history_length)
        self._vel_std = self._positive("initial_velocity_std_mps", initial_velocity_std_mps)
        self._acc_std = self._positive("initial_acceleration_std_mps2", initial_acceleration_std_mps2)
        min_std = float(min_measurement_std_m)
        if not math.isfinite(min_std) or min_std < 0.0:
            raise PredictorConfigError(f"min_measurement_std_m must be >= 0 m, got {min_std!r}")
        self._R_floor = min_std**2 * np.eye(3)
        self._t: float | None = None
        self._x = np.zeros(self._n)
        self._P = np.eye(self._n)
        self._history: deque[_Fused] = deque(maxlen=self._history_length)
        # (F, Q) by dt: a camera at a fixed rate repeats the same few intervals, and
        # the two Kronecker products cost more than the rest of a fusion.
        self._transitions: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._eye_n = np.eye(self._n)
        self._init_time: float | None = None
        self.fused_count = 0
        self.rejected_count = 0
        self.reordered_count = 0

    @staticmethod
    def _positive(name: str, value: float) -> float:
        value = float(value)
        if not math.isfinite(value) or value <= 0.0:
            raise PredictorConfigError(f"{name} must be a finite number > 0, got {value!r}")
        return value

    # ------------------------------------------------------------------ properties
    @property
    def model(self) -> MotionModel:
        """Kinematic model."""
        return self._model

    @property
    def n_state(self) -> int:
        """State dimension: 6 (CV) or 9 (CA)."""
        return self._n

    @property
    def process_noise(self) -> float:
        """Spectral density ``q`` of the process noise."""
        return self._q

    @property
    def initialized(self) -> bool:
        """Whether the filter has a state to predict from."""
        return self._t is not None

    @property
    def time(self) -> float:
        """Time of the posterior (last fused measurement or initialisation), s."""
        return self._require_initialized()

    @property
    def state(self) -> NDArray[np.float64]:
        """Posterior mean at :attr:`time`, shape (n_state,) (a copy)."""
        self._require_initialized()
        return self._x.copy()

    # ------------------------------------------------------------------ internals
    def _require_initialized(self) -> float:
        if self._t is None:
            raise PredictorNotInitializedError("FeaturePredictor has no state yet: call initialize() or update() first")
        return self._t

    def _transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(F, Q)`` over ``dt``; the arrays are shared (memoised): never modify them."""
        hit = self._transitions.get(dt)
        if hit is not None:
            return hit
        F = np.kron(_transition_1d(self._order, dt), np.eye(3))
        # |dt|: a query before the posterior time is a (conservative)
        # retrodiction of the mean, not a smoother; its covariance still grows.
        Q = np.kron(_process_noise_1d(self._order, abs(dt), self._q), np.eye(3))
        F.setflags(write=False)
        Q.setflags(write=False)
        if len(self._transitions) >= _TRANSITION_CACHE_SIZE:
            self._transitions.clear()
        self._transitions[dt] = (F, Q)
        return F, Q

    def _propagate(
        self, x: NDArray[np.float64], P: NDArray[np.float64], dt: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if dt == 0.0:
            return x, P
        F, Q = self._transition(dt)
        return F @ x, F @ P @ F.T + Q

    def _fuse(
        self,
        x: NDArray[np.float64],
        P: NDArray[np.float64],
        t_from: float,
        t_meas: float,
        z: NDArray[np.float64],
        R: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        x, P = self._propagate(x, P, t_meas - t_from)
        # H = [I3 0] selects the position: H P is P[0:3], H P H^T is P[0:3, 0:3], H x is x[0:3]
        # and K H is K in the first three columns (the same numbers as the products).
        S = P[0:3, 0:3] + R
        K = np.linalg.solve(S, P[0:3]).T  # P H^T S^-1, S symmetric
        x = x + K @ (z - x[0:3])
        # Joseph form keeps P symmetric positive definite under round-off,
        # which matters because the horizon queries extrapolate it.
        A = self._eye_n.copy()
        A[:, 0:3] -= K
        P = A @ P @ A.T + K @ R @ K.T
        return x, 0.5 * (P + P.T)

    @staticmethod
    def _check_vector(name: str, value: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (3,) or not np.isfinite(arr).all():
            raise PredictorConfigError(f"{name} must be 3 finite numbers, got shape {arr.shape}")
        return arr

    @staticmethod
    def _check_covariance(name: str, value: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (3, 3) or not np.isfinite(arr).all():
            raise PredictorConfigError(f"{name} must be a finite 3x3 matrix, got shape {arr.shape}")
        arr = 0.5 * (arr + arr.T)
        if _positive_definite_3x3(arr):
            return arr  # the usual case, decided without an eigen-decomposition (~5x cheaper)
        if np.min(np.linalg.eigvalsh(arr)) < -1e-12 * max(1.0, float(np.max(np.abs(arr)))):
            raise PredictorConfigError(f"{name} must be positive semi-definite")
        return arr

    # ------------------------------------------------------------------ public API
    def initialize(
        self,
        t: float,
        position: ArrayLike,
        covariance: ArrayLike,
        velocity: ArrayLike | None = None,
        velocity_covariance: ArrayLike | None = None,
    ) -> None:
        """Set the state at time ``t`` and clear the history.

        Parameters
        ----------
        t : float
            Time of the initial state, s. Later measurements captured before
            ``t`` are rejected.
        position : array_like, shape (3,)
            Feature position in W, m.
        covariance : array_like, shape (3, 3)
            Position covariance, m^2.
        velocity : array_like, shape (3,), optional
            Feature velocity in W, m/s; zero if omitted.
        velocity_covariance : array_like, shape (3, 3), optional
            Velocity covariance, m^2/s^2; ``initial_velocity_std_mps**2 * I``
            if omitted.
        """
        t = float(t)
        if not math.isfinite(t):
            raise PredictorConfigError(f"t must be finite, got {t!r}")
        x = np.zeros(self._n)
        P = np.zeros((self._n, self._n))
        x[0:3] = self._check_vector("position", position)
        P[0:3, 0:3] = self._check_covariance("covariance", covariance) + self._R_floor
        if velocity is not None:
            x[3:6] = self._check_vector("velocity", velocity)
        if velocity_covariance is not None:
            P[3:6, 3:6] = self._check_covariance("velocity_covariance", velocity_covariance)
        else:
            P[3:6, 3:6] = self._vel_std**2 * np.eye(3)
        if self._n == 9:
            P[6:9, 6:9] = self._acc_std**2 * np.eye(3)
        self._t, self._x, self._P = t, x, P
        self._init_time = t
        self._history.clear()

    def update(self, meas_time: float, position_W: ArrayLike, cov_W: ArrayLike) -> bool:
        """Fuse a position measurement taken at ``meas_time``.

        The first measurement of an uninitialised filter initialises it (zero
        velocity with the prior velocity spread). A measurement captured
        before :attr:`time` is fused at its capture time by rewinding the
        history (see the module notes); one older than the history, or older
        than the initialisation, is rejected.

        Parameters
        ----------
        meas_time : float
            Capture time of the measurement, s.
        position_W : array_like, shape (3,)
            Measured feature position in W, m.
        cov_W : array_like, shape (3, 3)
            Its covariance in W, m^2.

        Returns
        -------
        bool
            True if fused, False if rejected as too old.
        """
        t_m = float(meas_time)
        if not math.isfinite(t_m):
            raise PredictorConfigError(f"meas_time must be finite, got {t_m!r}")
        z = self._check_vector("position_W", position_W)
        R = self._check_covariance("cov_W", cov_W) + self._R_floor
        if self._t is None:
            self.initialize(t_m, z, R - self._R_floor)
            self.fused_count += 1
            return True
        if t_m >= self._t - _TIME_EPS:
            t_m = max(t_m, self._t)
            x_prev, P_prev, t_prev = self._x, self._P, self._t
            self._x, self._P = self._fuse(self._x, self._P, self._t, t_m, z, R)
            self._t = t_m
            self._history.append(_Fused(t_m, z, R, t_prev, x_prev, P_prev))
            self.fused_count += 1
            return True
        return self._fuse_out_of_order(t_m, z, R)

    def _fuse_out_of_order(self, t_m: float, z: NDArray[np.float64], R: NDArray[np.float64]) -> bool:
        entries = list(self._history)
        # First stored measurement strictly newer than the late one; the
        # posterior just before it is where the late one belongs.
        idx = next((i for i, e in enumerate(entries) if e.time > t_m), None)
        too_old = self._init_time is not None and t_m < self._init_time
        if idx is None or entries[idx].prior_time > t_m or too_old:
            self.rejected_count += 1
            return False
        start = entries[idx]
        x, P, t = start.prior_x, start.prior_P, start.prior_time
        replay = [(t_m, z, R)] + [(e.time, e.z, e.R) for e in entries[idx:]]
        rebuilt = entries[:idx]
        for t_e, z_e, R_e in replay:
            x_new, P_new = self._fuse(x, P, t, t_e, z_e, R_e)
            rebuilt.append(_Fused(t_e, z_e, R_e, t, x, P))
            x, P, t = x_new, P_new, t_e
        self._x, self._P, self._t = x, P, t
        self._history = deque(rebuilt, maxlen=self._history_length)
        self.fused_count += 1
        self.reordered_count += 1
        return True

    def state_at(self, t: float) -> NDArray[np.float64]:
        """Full predicted state mean at time ``t``, shape (n_state,).

        Parameters
        ----------
        t : float
            Query time, s; before :attr:`time` the mean is extrapolated backwards.
        """
        t_post = self._require_initialized()
        F, _ = self._transition(float(t) - t_post)
        return F @ self._x

    def predict(self, t_query: ArrayLike, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Predicted ``[M, M_dot]`` at the given times, without changing the filter.

        Parameters
        ----------
        t_query : array_like, shape (K,) or scalar
            Query times, s; normally at or after :attr:`time`.
        out : ndarray, shape (K, 6), float64, optional
            Receives the result (it may be a strided view); a new array if omitted.

        Returns
        -------
        ndarray, shape (K, 6)
            Rows ``[M (3) m, M_dot (3) m/s]`` in W (``out`` if given); a scalar query gives (1, 6).
        """
        t_post = self._require_initialized()
        dt = np.atleast_1d(np.asarray(t_query, dtype=float)) - t_post
        if dt.ndim != 1:
            raise PredictorConfigError(f"t_query must be a scalar or 1-D, got shape {dt.shape}")
        dt = dt[:, None]
        x = self._x
        if out is None:
            out = np.empty((dt.shape[0], 6))
        elif not isinstance(out, np.ndarray) or out.shape != (dt.shape[0], 6) or out.dtype != np.float64:
            raise PredictorConfigError(
                f"out must be a float64 array of shape ({dt.shape[0]}, 6), got {type(out).__name__} "
                f"{getattr(out, 'dtype', '')} of shape {np.shape(out)}"
            )
        # The same floating-point operations as pos = (dt v + p) (+ (dt^2 / 2) a), vel = dt a + v (or v),
        # in fewer calls: each numpy call on these small arrays costs more than its arithmetic.
        if self._n == 9:
            np.multiply(dt, x[3:9], out=out)  # [dt v, dt a]
            out += x[0:6]  # [dt v + p, dt a + v]
            half_dt2 = dt * dt
            half_dt2 *= 0.5  # exact: a power of two
            out[:, 0:3] += half_dt2 * x[6:9]
        else:
            pos = out[:, 0:3]
            np.multiply(dt, x[3:6], out=pos)
            pos += x[0:3]
            out[:, 3:6] = x[3:6]
        return out

    def covariance_at(self, t: float) -> NDArray[np.float64]:
        """Predicted state covariance at time ``t``, shape (n_state, n_state).

        Units follow the state (m^2, m^2/s, ...). Without new measurements it
        grows with ``|t - time|``.

        Parameters
        ----------
        t : float
            Query time, s; before :attr:`time` the covariance grows with ``|t - time|`` too.
        """
        t_post = self._require_initialized()
        _, P = self._propagate(self._x, self._P, float(t) - t_post)
        return P.copy()

    def predict_horizon(self, t_now: float, dt: float, N: int) -> NDArray[np.float64]:
        """Predicted ``[M, M_dot]`` at the controller's shooting nodes.

        Parameters
        ----------
        t_now : float
            Time of node 0, s.
        dt : float
            Node spacing, s, > 0.
        N : int
            Number of intervals, >= 0.

        Returns
        -------
        ndarray, shape (N + 1, 6)
            Row k is the prediction at ``t_now + k * dt``.
        """
        dt = self._positive("dt", dt)
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 0:
            raise PredictorConfigError(f"N must be an integer >= 0, got {N!r}")
        return self.predict(float(t_now) + dt * np.arange(int(N) + 1))
