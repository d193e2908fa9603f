"""Force allocation of a platform: the hover forces and the largest vertical force.

Small bounded least-squares and linear programmes over the thrust box.  SciPy's
solvers are imported only when a problem needs them: the hover forces of a
usual platform are the minimum-norm solution, found with numpy alone, so that
loading a platform does not pay for ``scipy.optimize``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import PlatformError

if TYPE_CHECKING:
    from .platform import Platform

__all__ = ["hover_thrusts", "hover_wrench", "max_vertical_force"]


def hover_wrench(platform: Platform) -> np.ndarray:
    """``[0, 0, m g, 0, 0, 0]``: the force (N) and moment (N m) in B that hold a level hover, shape (6,)."""
    return np.array([0.0, 0.0, platform.weight, 0.0, 0.0, 0.0])


def hover_thrusts(platform: Platform) -> np.ndarray:
    """The minimum-norm forces with ``G gamma = [0, 0, m g, 0, 0, 0]`` inside the thrust box, N, shape (n,).

    Raises
    ------
    PlatformError
        If no forces within the limits produce the hover wrench.
    """
    G = platform.allocation_matrix()
    w = hover_wrench(platform)
    lo, hi = platform.thrust_bounds
    tol = 1e-7 * platform.weight
    gamma = np.linalg.pinv(G) @ w
    if np.all(gamma >= lo - 1e-12) and np.all(gamma <= hi + 1e-12):
        if np.linalg.norm(G @ gamma - w) <= tol:
            return np.clip(gamma, lo, hi)
    # The minimum-norm solution violates a bound: trade a tiny norm penalty
    # against the exact wrench, inside the box ...
    from scipy.optimize import lsq_linear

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


def max_vertical_force(platform: Platform) -> float:
    """Largest ``F_z`` (N) in B over the thrust box, at zero lateral force and zero moment; NaN if infeasible."""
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
