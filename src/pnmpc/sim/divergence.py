"""When a closed-loop run is lost: the checks behind :class:`~pnmpc.errors.SimulationDivergedError`.

A run has diverged when the plant's state is non-finite, when its roll or
pitch passes :data:`MAX_TILT_RAD` (the ZYX Euler angles' singularity is near),
or when B's origin is more than :data:`BELOW_GROUND_M` below the ground
(:func:`ground_height`).  The built-in plant has no floor, so a vehicle that
falls is seen only by its height; MuJoCo's floor stops it at the ground.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SimulationDivergedError

__all__ = ["BELOW_GROUND_M", "MAX_TILT_RAD", "check_diverged", "ground_height"]

#: Largest roll or pitch of a run that is not lost, rad.
MAX_TILT_RAD = math.radians(85.0)

#: How far B's origin may be below the ground, m: a crash on any vehicle, while a landed start
#: (B near the ground on the built-in plant) may dip a few cm before its thrust builds.
BELOW_GROUND_M = 0.1


def ground_height(initial_position_z: float, feature_heights: np.ndarray) -> float:
    """The ground's height, m: the plane z = 0 (MuJoCo's floor, where the markers lie), or lower.

    Lower when the run starts the vehicle (``initial_position_z``) or a feature
    (``feature_heights``, (P,)) below it: such a scenario puts its ground there.
    """
    lowest = [0.0, float(initial_position_z)]
    if np.size(feature_heights):
        lowest.append(float(np.min(feature_heights)))
    return min(lowest)


def check_diverged(name: str, t: float, body: np.ndarray, ground_z: float) -> None:
    """Raise :class:`SimulationDivergedError` if the run ``name`` is lost at time ``t``.

    Parameters
    ----------
    name : str
        The scenario's name, for the message.
    t : float
        Plant time, s.
    body : ndarray, shape (12,)
        ``[p, v, eta, omega]`` (m, m/s, rad, rad/s).
    ground_z : float
        The ground's height, m (:func:`ground_height`).
    """
    if not np.isfinite(body).all() or max(abs(body[6]), abs(body[7])) > MAX_TILT_RAD:
        raise SimulationDivergedError(
            f"{name}: the vehicle diverged at t = {t:.3f} s "
            f"(roll {math.degrees(body[6]):.1f} deg, pitch {math.degrees(body[7]):.1f} deg)"
        )
    if body[2] < ground_z - BELOW_GROUND_M:
        raise SimulationDivergedError(
            f"{name}: the vehicle went through the ground at t = {t:.3f} s "
            f"(z = {body[2]:.2f} m, more than {BELOW_GROUND_M:g} m below the ground, z = {ground_z:g} m)"
        )
