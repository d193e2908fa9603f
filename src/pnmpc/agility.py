"""What a platform can do: thrust rates, motor lag, angular and linear acceleration.

:class:`Agility` condenses a :class:`~pnmpc.platform.Platform` into a few
figures a user can compare with a manoeuvre, all computed at (or around) a
level hover from the motor model and the thrust box of ``docs/formats.md``:

- the thrust-rate bounds at hover (eq. 9 at the hover forces) and the motor's
  time constant there;
- how long a rotor takes from its hover thrust to its maximum at full torque;
- the roll, pitch and yaw angular acceleration available at hover, and an
  estimate of the time to tilt 30 deg;
- the largest horizontal acceleration the platform can sustain at constant
  altitude, tilted (any platform) and level (fully actuated ones only).

:func:`scenario_demand` and :func:`check_scenario` compare the last figure with
the acceleration of a scenario's marker, so ``pnmpc simulate`` can warn before
a run that the vehicle cannot keep up.

Pure numpy/scipy: nothing here loads acados or casadi.  SI units throughout.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import linprog, minimize_scalar

from .motor_model import constant_thrust_rate_bounds

if TYPE_CHECKING:
    from .platform import Platform
    from .sim.scenario import Scenario

__all__ = [
    "TILT_ANGLE_RAD",
    "Agility",
    "centroid_demand",
    "check_scenario",
    "scenario_demand",
    "spin_time",
]

#: Tilt of the :attr:`Agility.tilt_time_s` estimate, rad (30 deg).
TILT_ANGLE_RAD = math.radians(30.0)

#: Sampling step of :func:`scenario_demand`, s.
DEMAND_SAMPLE_S = 1e-3


def _readonly(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------- record


@dataclass(frozen=True, eq=False)
class Agility:
    """Agility figures of a platform at level hover.

    Build it with :meth:`from_platform`.  Per-rotor figures are arrays in the
    platform's rotor order.

    Attributes
    ----------
    platform_name : str
        ``Platform.name``.
    thrust_to_weight : float
        ``Platform.thrust_to_weight()``: largest vertical force at level
        attitude and zero moment over the weight, dimensionless.
    gamma_dot_min_nps, gamma_dot_max_nps : ndarray, shape (n,)
        Thrust-rate bounds at the hover forces, N/s: the ``u`` that
        ``tau_min`` and ``tau_max`` give at the hover rotor speeds (eq. 9,
        ``pnmpc.motor_model.constant_thrust_rate_bounds``).
    motor_time_constant_s : ndarray, shape (n,)
        ``J_r / (2 c_tau w_hover)``, s: the time constant of the rotor speed
        linearised about hover, torque held.
    ramp_to_max_thrust_s : ndarray, shape (n,)
        Time from the hover thrust to ``thrust_max`` at ``tau_max``, s, from
        the rotor ODE ``J_r w_dot = tau_max - c_tau w^2`` (closed form,
        :func:`spin_time`); ``inf`` when ``thrust_max`` is the steady state of
        ``tau_max`` (a torque-limited rotor only tends to it).
    angular_acc_radps2 : ndarray, shape (3,)
        Largest ``|omega_dot|`` about body x (roll), y (pitch) and z (yaw) at
        hover, rad/s^2: forces within ``[gamma_min, gamma_max]``, the body-z
        force equal to the weight, zero angular acceleration about the other
        two axes (the lateral force of a tilted-rotor platform is left free).
        The larger of the two senses of each axis.
    tilt_time_s : float
        Estimated time to roll from level hover to ``TILT_ANGLE_RAD`` (30 deg)
        and stop there, s; see :meth:`from_platform` for what it assumes.
    max_horizontal_acc_tilted_mps2 : float
        Largest horizontal acceleration sustained at constant altitude with
        any attitude and zero moment, m/s^2: ``sqrt(|F|max^2 - (m g)^2) / m``,
        with ``|F|max`` the largest force at zero moment within the thrust box;
        ``g sqrt((T/W)^2 - 1)`` for a collinear quadrotor.  Best direction.
    max_horizontal_acc_level_mps2 : float
        Largest horizontal acceleration at level attitude, constant altitude
        and zero moment, m/s^2 (best direction): 0 for collinear rotors,
        > 0 for a fully actuated platform (``rank(G) = 6``).
    """

    platform_name: str
    thrust_to_weight: float
    gamma_dot_min_nps: np.ndarray
    gamma_dot_max_nps: np.ndarray
    motor_time_constant_s: np.ndarray
    ramp_to_max_thrust_s: np.ndarray
    angular_acc_radps2: np.ndarray
    tilt_time_s: float
    max_horizontal_acc_tilted_mps2: float
    max_horizontal_acc_level_mps2: float

    @classmethod
    def from_platform(cls, platform: Platform) -> Agility:
        """Compute the figures of ``platform``.

        The tilt-time estimate ``min over s in (0, 1] of 2 sqrt(theta / (s
        alpha)) + t_ramp(s)`` assumes:

        - a bang-bang roll: constant angular acceleration ``s alpha`` for half
          the manoeuvre, ``-s alpha`` for the other half (``alpha``: the roll
          figure of ``angular_acc_radps2``, forces of its LP optimum); the
          fraction ``s`` trades acceleration for a shorter motor ramp;
        - the rotors move from their hover forces to ``hover + s (optimum -
          hover)`` at full torque (``tau_max`` up, ``tau_min`` down) and the
          moment arrives as a pure delay equal to the slowest rotor's ramp
          ``t_ramp(s)``; the reversal halfway costs no extra time;
        - rigid-body roll only: no gyroscopic or rotor-reaction terms, and the
          vertical force stays the weight (no altitude loss as it tilts).

        Neither a bound nor a simulation: an order of magnitude to compare
        platforms and manoeuvres, ``>= 2 sqrt(theta / alpha)``.

        Parameters
        ----------
        platform : Platform

        Returns
        -------
        Agility
        """
        hover = platform.hover_thrusts()
        w_hover = platform.speed_from_thrust(hover)
        u_lo, u_hi = constant_thrust_rate_bounds(platform)
        c_tau = platform.drag_coefficients
        j_r = platform.rotor_inertias
        _, tau_hi = platform.torque_bounds
        _, w_upper = platform.speed_bounds
        ramp = np.array(
            [spin_time(j_r[i], c_tau[i], tau_hi[i], w_hover[i], w_upper[i]) for i in range(platform.n_rotors)]
        )
        acc = np.zeros(3)
        roll_forces = hover
        for axis in range(3):
            acc[axis], forces = _axis_acceleration(platform, axis)
            if axis == 0:
                roll_forces = forces
        return cls(
            platform_name=platform.name,
            thrust_to_weight=platform.thrust_to_weight(),
            gamma_dot_min_nps=_readonly(u_lo),
            gamma_dot_max_nps=_readonly(u_hi),
            motor_time_constant_s=_readonly(platform.motor_time_constants(platform.hover_thrusts())),
            ramp_to_max_thrust_s=_readonly(ramp),
            angular_acc_radps2=_readonly(acc),
            tilt_time_s=_tilt_time(platform, acc[0], roll_forces, TILT_ANGLE_RAD),
            max_horizontal_acc_tilted_mps2=_max_horizontal_acc(platform, level=False),
            max_horizontal_acc_level_mps2=_max_horizontal_acc(platform, level=True),
        )

    def lines(self) -> list[str]:
        """The agility block of ``pnmpc platform show``, one figure a line."""
        roll, pitch, yaw = self.angular_acc_radps2
        rows = [
            (
                "thrust rate at hover",
                f"{_span(self.gamma_dot_min_nps, '+.4g')} .. {_span(self.gamma_dot_max_nps, '+.4g')} N/s",
            ),
            (
                "motor time constant at hover",
                f"{_span(self.motor_time_constant_s, '.3g')} s; hover -> max thrust "
                f"at full torque {_span(self.ramp_to_max_thrust_s, '.3g')} s",
            ),
            ("angular acceleration", f"roll {roll:.4g}, pitch {pitch:.4g}, yaw {yaw:.4g} rad/s^2"),
            (f"time to tilt {math.degrees(TILT_ANGLE_RAD):.0f} deg (roll)", f"{self.tilt_time_s:.3g} s"),
            (
                "max horizontal acceleration",
                f"{self.max_horizontal_acc_tilted_mps2:.4g} m/s^2 tilted, "
                f"{self.max_horizontal_acc_level_mps2:.4g} m/s^2 level (constant altitude)",
            ),
        ]
        width = max(len(label) for label, _ in rows) + 1
        return ["agility at level hover (motor model and thrust box; estimates, no aerodynamics):"] + [
            f"  {label + ':':<{width}} {text}" for label, text in rows
        ]


def _span(values: np.ndarray, spec: str) -> str:
    """``min..max`` of per-rotor values, or one value when they print the same."""
    lo, hi = f"{float(np.min(values)):{spec}}", f"{float(np.max(values)):{spec}}"
    return lo if lo == hi else f"{lo}..{hi}"


# --------------------------------------------------------------------------- motor


def spin_time(rotor_inertia: float, drag: float, torque: float, w0: float, w1: float) -> float:
    """Time for a rotor to go from ``w0`` to ``w1`` at a constant motor torque.

    Closed-form solution of ``J_r w_dot = tau - c_tau w^2``: the speed moves
    monotonically towards its steady state (``sqrt(tau / c_tau)`` for
    ``tau > 0``, zero otherwise) and never reaches it.

    Parameters
    ----------
    rotor_inertia : float
        ``J_r``, kg m^2, > 0.
    drag : float
        ``c_tau``, N m/(rad/s)^2, > 0.
    torque : float
        ``tau``, N m.
    w0, w1 : float
        Initial and final speeds, rad/s, > 0.

    Returns
    -------
    float
        Time, s; ``inf`` when ``w1`` is not strictly between ``w0`` and the
        steady-state speed (``0`` when ``w1 == w0``).
    """
    if w1 == w0:
        return 0.0
    j, c = float(rotor_inertia), float(drag)
    w_steady = math.sqrt(torque / c) if torque > 0.0 else 0.0
    if not (min(w0, w_steady) < w1 < max(w0, w_steady)):
        return math.inf
    if torque > 0.0:  # dt = J dw / (c (a^2 - w^2)), on either side of a
        a = w_steady

        def f(w: float) -> float:
            return j / (2.0 * c * a) * math.log(abs((a + w) / (a - w)))

    elif torque == 0.0:  # dt = -J dw / (c w^2)

        def f(w: float) -> float:
            return j / (c * w)

    else:  # dt = -J dw / (c (b^2 + w^2))
        b = math.sqrt(-torque / c)

        def f(w: float) -> float:
            return -j / (c * b) * math.atan(w / b)

    return abs(f(w1) - f(w0))


def _ramp_time(platform: Platform, start: np.ndarray, target: np.ndarray) -> float:
    """Slowest rotor's time from forces ``start`` to ``target`` at full torque, s."""
    w0 = platform.speed_from_thrust(start)
    w1 = platform.speed_from_thrust(target)
    tau_lo, tau_hi = platform.torque_bounds
    c_tau, j_r = platform.drag_coefficients, platform.rotor_inertias
    times = [
        spin_time(j_r[i], c_tau[i], tau_hi[i] if w1[i] > w0[i] else tau_lo[i], w0[i], w1[i])
        for i in range(platform.n_rotors)
    ]
    return max(times)


# --------------------------------------------------------------------------- attitude


def _axis_acceleration(platform: Platform, axis: int) -> tuple[float, np.ndarray]:
    """Largest ``|omega_dot[axis]|`` at hover (LP) and the forces that give it.

    Returns
    -------
    alpha : float
        rad/s^2 (0 if the LP fails).
    forces : ndarray, shape (n,)
        N; the hover forces if the LP fails.
    """
    G = platform.allocation_matrix()
    ang = np.linalg.solve(platform.inertia, G[3:6])  # J^-1 G[3:6], (3, n)
    others = [k for k in range(3) if k != axis]
    a_eq = np.vstack([G[2], ang[others]])
    b_eq = np.array([platform.weight, 0.0, 0.0])
    bounds = list(zip(*platform.thrust_bounds))
    best, forces = 0.0, platform.hover_thrusts()
    for sign in (1.0, -1.0):
        res = linprog(-sign * ang[axis], A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
        if res.success and sign * ang[axis] @ res.x > best:
            best, forces = float(sign * ang[axis] @ res.x), np.asarray(res.x)
    return best, forces


def _tilt_time(platform: Platform, alpha: float, optimum: np.ndarray, theta: float) -> float:
    """Estimate of :attr:`Agility.tilt_time_s` (assumptions in ``from_platform``), s."""
    if not alpha > 0.0:
        return math.inf
    hover = platform.hover_thrusts()

    def total(s: float) -> float:
        return 2.0 * math.sqrt(theta / (s * alpha)) + _ramp_time(platform, hover, hover + s * (optimum - hover))

    grid = np.linspace(0.02, 1.0, 50)
    values = np.array([total(s) for s in grid])
    k = int(np.argmin(values))
    if not math.isfinite(values[k]):
        return math.inf
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(total, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
    return float(min(values[k], res.fun)) if res.success else float(values[k])


# --------------------------------------------------------------------------- translation


def _max_norm_on_vertices(a_eq: np.ndarray, b_eq: np.ndarray, out: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest ``|out @ gamma|`` over ``{lo <= gamma <= hi, a_eq gamma = b_eq}``.

    A convex function peaks at a vertex of the polytope; a vertex has all but
    ``rank(a_eq)`` forces at a bound.  Every such choice is solved exactly, so
    the answer is exact (not sampled).  Returns ``nan`` for an empty polytope.
    """
    u, sv, _ = np.linalg.svd(a_eq, full_matrices=False)
    r = int(np.sum(sv > 1e-10 * sv[0])) if sv.size else 0
    a = u[:, :r].T @ a_eq  # full row rank, same solutions
    b = u[:, :r].T @ b_eq
    n = lo.size
    tol = 1e-9 * max(float(np.max(hi)), 1.0)
    best = math.nan
    for free in itertools.combinations(range(n), r):
        fixed = [i for i in range(n) if i not in free]
        m = a[:, list(free)]
        if r and np.linalg.cond(m) > 1e10:
            continue
        picks = np.array(list(itertools.product((0, 1), repeat=len(fixed))), dtype=int).reshape(
            2 ** len(fixed), len(fixed)
        )
        g_fixed = np.where(picks == 0, lo[fixed], hi[fixed])  # (K, n - r)
        gamma = np.empty((picks.shape[0], n))
        gamma[:, fixed] = g_fixed
        if r:
            gamma[:, list(free)] = np.linalg.solve(m, (b[:, None] - a[:, fixed] @ g_fixed.T)).T
        ok = np.all((gamma >= lo - tol) & (gamma <= hi + tol), axis=1)
        if ok.any():
            norms = np.linalg.norm(gamma[ok] @ out.T, axis=1)
            best = float(np.nanmax([best, norms.max()]))
    return best


def _max_horizontal_acc(platform: Platform, level: bool) -> float:
    """:attr:`Agility.max_horizontal_acc_tilted_mps2` or ``..._level_mps2``, m/s^2."""
    G = platform.allocation_matrix()
    lo, hi = platform.thrust_bounds
    w = platform.weight
    if level:  # body = world up to yaw: F_z = m g, zero moment, maximise |F_xy|
        f_xy = _max_norm_on_vertices(G[2:6], np.array([w, 0.0, 0.0, 0.0]), G[0:2], lo, hi)
        return f_xy / platform.mass
    # zero moment; any attitude turns the largest force so that its vertical part is m g
    f_max = _max_norm_on_vertices(G[3:6], np.zeros(3), G[0:3], lo, hi)
    return math.sqrt(max(f_max**2 - w**2, 0.0)) / platform.mass


# --------------------------------------------------------------------------- scenarios


def scenario_demand(scenario: Scenario, sample_s: float = DEMAND_SAMPLE_S) -> np.ndarray:
    """Peak horizontal acceleration of each feature's motion over the run.

    The motions give exact velocities; the acceleration is their central
    finite difference on a ``sample_s`` grid over ``[0, duration_s]``.

    Parameters
    ----------
    scenario : Scenario
    sample_s : float
        Sampling step, s, > 0.

    Returns
    -------
    ndarray, shape (P,)
        Peak ``|a_xy|`` per feature, m/s^2 (the vertical part is left out: it
        is compared with a horizontal figure).
    """
    t = _demand_times(scenario, sample_s)
    return np.array([_peak_horizontal_acc(np.asarray(m.state(t))[:, 3:6], t) for m in scenario.features])


def _demand_times(scenario: Scenario, sample_s: float) -> np.ndarray:
    n = max(3, int(math.ceil(scenario.duration_s / sample_s)) + 1)
    return np.linspace(0.0, scenario.duration_s, n)


def _peak_horizontal_acc(vel: np.ndarray, t: np.ndarray) -> float:
    acc = np.gradient(vel, t, axis=0)
    return float(np.max(np.linalg.norm(acc[:, 0:2], axis=1)))


def centroid_demand(scenario: Scenario, sample_s: float = DEMAND_SAMPLE_S) -> float:
    """Peak horizontal acceleration of the centroid of all the features, m/s^2 (as :func:`scenario_demand`)."""
    t = _demand_times(scenario, sample_s)
    vel = np.mean([np.asarray(m.state(t))[:, 3:6] for m in scenario.features], axis=0)
    return _peak_horizontal_acc(vel, t)


def check_scenario(scenario: Scenario, agility: Agility | None = None) -> str | None:
    """A warning when the followed marker asks more than the platform can give.

    Only a ``follow_feature`` or ``follow_centroid`` reference is checked:
    the peak horizontal acceleration of its feature (:func:`scenario_demand`)
    or of the centroid (:func:`centroid_demand`) against
    :attr:`Agility.max_horizontal_acc_tilted_mps2` of the scenario's platform.

    Parameters
    ----------
    scenario : Scenario
    agility : Agility, optional
        Of ``scenario.platform``; computed when None.

    Returns
    -------
    str or None
        One line without a prefix (the command line adds ``pnmpc: warning:``),
        or None when the platform can keep up or the reference follows no
        feature.
    """
    from .sim.reference import ReferenceType

    if scenario.reference.type is ReferenceType.FOLLOW_FEATURE:
        j = scenario.reference.generator.feature
        demand, what = float(scenario_demand(scenario)[j]), f"the followed feature ({j + 1})"
    elif scenario.reference.type is ReferenceType.FOLLOW_CENTROID:
        demand, what = centroid_demand(scenario), "the followed centroid of the features"
    else:
        return None
    ag = agility if agility is not None else Agility.from_platform(scenario.platform)
    capacity = ag.max_horizontal_acc_tilted_mps2
    if demand <= capacity:
        return None
    return (
        f"scenario '{scenario.name}': {what} accelerates up to {demand:.3g} m/s^2 "
        f"horizontally, more than the {capacity:.3g} m/s^2 that platform '{ag.platform_name}' "
        f"(thrust-to-weight {ag.thrust_to_weight:.2f}) can sustain at constant altitude; it will fall behind"
    )
