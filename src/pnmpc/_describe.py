"""Text rendering of a platform for ``pnmpc platform show``."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .agility import Agility
from .model import constant_thrust_rate_bounds

if TYPE_CHECKING:
    from .platform import Platform


def _matrix(a: np.ndarray, indent: str = "  ") -> str:
    return "\n".join(indent + " ".join(f"{v:9.4f}" for v in row) for row in np.atleast_2d(a))


def _vector(a: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in a) + "]"


def describe_platform(platform: "Platform") -> str:
    """Allocation matrix, rank, hover forces, thrust-to-weight, every bound and the agility figures."""
    G = platform.allocation_matrix()
    hover = platform.hover_thrusts()
    g_lo, g_hi = platform.thrust_bounds
    u_lo, u_hi = constant_thrust_rate_bounds(platform)
    w_lo, w_hi = platform.speed_bounds
    t_lo, t_hi = platform.torque_bounds
    s = platform.sensor
    lines = [
        f"platform {platform.name}  ({platform.source})",
        f"  rotors n = {platform.n_rotors}, mass = {platform.mass:.4g} kg, g = {platform.gravity:.4g} m/s^2",
        f"  inertia [kg m^2]:",
        _matrix(platform.inertia, "    "),
        f"allocation matrix G (6 x {platform.n_rotors}); rows Fx Fy Fz [N/N], Mx My Mz [N m/N]:",
        _matrix(G),
        f"rank(G) = {platform.allocation_rank()}"
        + ("  (fully actuated)" if platform.allocation_rank() == 6 else "  (underactuated)"),
        f"hover forces gamma_hover [N]: {_vector(hover)}",
        f"hover rotor speeds [rad/s]:   {_vector(platform.speed_from_thrust(hover))}",
        f"thrust-to-weight ratio: {platform.thrust_to_weight():.3f}",
        f"rotor speed bounds [rad/s]:   [{_vector(w_lo)}, {_vector(w_hi)}]",
        f"motor torque bounds [N m]:    [{_vector(t_lo)}, {_vector(t_hi)}]",
        f"gamma bounds (eq. 8) [N]:     [{_vector(g_lo)}, {_vector(g_hi)}]",
        f"gamma_dot bounds at hover (eq. 9 / 14f) [N/s]: [{_vector(u_lo)}, {_vector(u_hi)}]",
        f"sensor: position {_vector(s.position)} m, optical axis (B) {_vector(s.optical_axis)}, "
        f"FoV half-angle {math.degrees(s.fov_half_angle):.4g} deg (cos = {s.cos_fov:.4f})",
        *Agility.from_platform(platform).lines(),
    ]
    return "\n".join(lines)
