"""A family of platforms nobody tuned for, generated deterministically from a seed.

Tests import it (``import platform_family``) or take the session fixture
``platform_family`` of ``conftest.py`` (the list of :class:`pnmpc.Platform`).
Every platform is built through :meth:`pnmpc.Platform.from_dict`, the same
validation as a platform file.

The family (:func:`family_specs`) has eight platforms drawn by Latin-hypercube
sampling (each property's eight values fall in eight different eighths of its
range, so the family spans at least 75 % of every range) plus three corner
cases put in on purpose.  X quadrotors and tilted hexarotors alternate; a
hexarotor's rotors are tilted about their arms, alternately to either side
(like the ``hex_tilted`` preset), and its spins alternate with the tilt side.

=========================  =========================  ======================================
property                   range                      how
=========================  =========================  ======================================
mass                       0.5 - 3 kg
arm length                 0.1 - 0.3 m                rotors on a circle of this radius
thrust-to-weight           1.8 - 3.5                  sets ``c_f`` (hits it exactly)
rotor inertia ``J_r``      1e-5 - 1e-4 kg m^2         log-uniform
FoV half-angle             35 - 45 deg                intrinsics from it (640 x 480)
hexarotor tilt             15 - 35 deg                spread over the hexarotors
``kappa = c_tau / c_f``    0.01 - 0.02 m
``speed_max``              ~ 1100 sqrt(0.17 m / arm)  smaller propellers spin faster
``speed_min``              5 - 10 % of ``speed_max``
``torque_max``             1.2 - 1.6 x ``c_tau w_max^2``  so ``speed_max`` is reachable
``torque_min``             0
inertia                    from mass and arm          45 % of the mass in the rotor ring,
                                                      the rest a sphere of radius 0.35 arm
=========================  =========================  ======================================

Corner cases: the slowest motors (``J_r = 1e-4`` on a 0.6 kg quadrotor: motor
time constant 1.8 s at hover), a heavy 3 kg hexarotor with thrust-to-weight
1.8, a small 0.5 kg quadrotor with fast motors (``J_r = 1e-5``, ``kappa`` 0.02 m,
torque margin 1.6 and a 900 rad/s propeller rather than the size rule's: time
constant 0.098 s; the 2.9 kg hexarotor's large propellers are faster still).

Agility figures of the default family (``agility_table(platform_family())``;
``tests/test_platform_family.py`` checks that this table is current):

.. agility-table

| platform | n | T/W | J_r [kg m^2] | thrust rate at hover [N/s] | motor time constant [s] | hover to max thrust [s] | roll / pitch / yaw acc [rad/s^2] | tilt 30 deg [s] | horizontal acc tilted / level [m/s^2] |
|---|---|---|---|---|---|---|---|---|---|
| fam_quad_1p3kg_tw2p9 | 4 | 2.91 | 6.1e-05 | -11.2 .. +32.4 | 0.276 | 0.211 | 112 / 112 / 6.26 | 0.356 | 26.8 / 0 |
| fam_hex15_1p7kg_tw3p4 | 6 | 3.44 | 1.9e-05 | -22 .. +91 | 0.127 | 0.0765 | 221 / 191 / 20.9 | 0.224 | 32.3 / 2.58 |
| fam_quad_2p2kg_tw1p8 | 4 | 1.84 | 3.9e-05 | -25.4 .. +40.5 | 0.209 | 0.129 | 165 / 165 / 13.1 | 0.269 | 15.1 / 0 |
| fam_hex28_2p9kg_tw3p2 | 6 | 3.23 | 1.1e-05 | -212 .. +628 | 0.0251 | 0.0235 | 118 / 102 / 31.8 | 0.199 | 30.1 / 5.09 |
| fam_quad_1p0kg_tw2p0 | 4 | 2.04 | 9.1e-05 | -2.47 .. +5.52 | 0.983 | 0.498 | 121 / 121 / 4.97 | 0.502 | 17.5 / 0 |
| fam_hex34_0p5kg_tw2p6 | 6 | 2.65 | 1.8e-05 | -2.69 .. +6.45 | 0.389 | 0.329 | 178 / 154 / 68.8 | 0.332 | 24.1 / 5.58 |
| fam_quad_2p4kg_tw2p2 | 4 | 2.24 | 2.9e-05 | -34.4 .. +73 | 0.17 | 0.115 | 263 / 263 / 24 | 0.227 | 19.6 / 0 |
| fam_hex21_1p9kg_tw2p7 | 6 | 2.73 | 4.7e-05 | -9.98 .. +31.6 | 0.329 | 0.189 | 113 / 97.8 / 26.4 | 0.373 | 24.9 / 3.33 |
| fam_quad_0p6kg_tw2p2 | 4 | 2.2 | 0.0001 | -0.82 .. +1.52 | 1.79 | 1.45 | 182 / 182 / 13.6 | 0.529 | 19.2 / 0 |
| fam_hex30_3p0kg_tw1p8 | 6 | 1.8 | 6e-05 | -31.9 .. +42.8 | 0.177 | 0.135 | 69.2 / 59.9 / 28.6 | 0.376 | 14.7 / 2.97 |
| fam_quad_0p5kg_tw3p5 | 4 | 3.5 | 1e-05 | -12.5 .. +57.5 | 0.0981 | 0.0516 | 272 / 272 / 40.6 | 0.194 | 32.9 / 0 |
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from pnmpc import CameraIntrinsics, Platform
from pnmpc.agility import Agility

__all__ = [
    "DEFAULT_SEED",
    "RANGES",
    "FamilyKind",
    "FamilySpec",
    "agility_table",
    "build_platform",
    "family_specs",
    "platform_dict",
    "platform_family",
]

DEFAULT_SEED = 2027

#: The ranges the family spans, ``property: (low, high)`` in the units of :class:`FamilySpec`.
RANGES: dict[str, tuple[float, float]] = {
    "mass_kg": (0.5, 3.0),
    "arm_m": (0.1, 0.3),
    "thrust_to_weight": (1.8, 3.5),
    "rotor_inertia": (1e-5, 1e-4),
    "fov_half_angle_deg": (35.0, 45.0),
    "tilt_deg": (15.0, 35.0),
    "kappa_m": (0.01, 0.02),
    "speed_min_fraction": (0.05, 0.10),
    "torque_margin": (1.2, 1.6),
}

_N_SAMPLED = 8
_RING_MASS_FRACTION = 0.45  # motors, propellers, arms
_BODY_RADIUS_PER_ARM = 0.35
_GRAVITY = 9.81


class FamilyKind(enum.Enum):
    """Airframe of a family member."""

    QUAD_X = "quad"
    HEX_TILTED = "hex"


@dataclass(frozen=True)
class FamilySpec:
    """The stated design of one family member (what its platform must show).

    Attributes
    ----------
    name : str
        Readable and unique, e.g. ``fam_quad_0p6kg_tw2p1``, ``fam_hex24_2p3kg_tw2p7``.
    kind : FamilyKind
    mass_kg : float
        kg.
    arm_m : float
        Distance from the centre of mass to each rotor, m.
    thrust_to_weight : float
        Largest vertical force at level attitude over the weight.
    rotor_inertia : float
        ``J_r``, kg m^2.
    fov_half_angle_deg : float
        deg.
    tilt_deg : float
        Rotor tilt about the arm, deg (0 for a quadrotor).
    kappa_m : float
        ``c_tau / c_f``, m.
    speed_min_fraction : float
        ``speed_min / speed_max``.
    torque_margin : float
        ``torque_max / (c_tau speed_max^2)``.
    speed_max : float
        rad/s.
    corner : str
        Why a corner case is in the family; empty for a sampled member.
    """

    name: str
    kind: FamilyKind
    mass_kg: float
    arm_m: float
    thrust_to_weight: float
    rotor_inertia: float
    fov_half_angle_deg: float
    tilt_deg: float
    kappa_m: float
    speed_min_fraction: float
    torque_margin: float
    speed_max: float
    corner: str = ""

    @property
    def n_rotors(self) -> int:
        """4 or 6."""
        return 4 if self.kind is FamilyKind.QUAD_X else 6


def _tag(value: float) -> str:
    return f"{value:.1f}".replace(".", "p")


def _name(kind: FamilyKind, mass: float, tw: float, tilt: float) -> str:
    airframe = "quad" if kind is FamilyKind.QUAD_X else f"hex{tilt:.0f}"
    return f"fam_{airframe}_{_tag(mass)}kg_tw{_tag(tw)}"


def _speed_max(arm: float, jitter: float) -> float:
    return 1100.0 * math.sqrt(0.17 / arm) * jitter


def _spec(kind, mass, arm, tw, j_r, fov, tilt, kappa, smin, margin, jitter, corner="", speed_max=None) -> FamilySpec:
    return FamilySpec(
        name=_name(kind, mass, tw, tilt),
        kind=kind,
        mass_kg=float(mass),
        arm_m=float(arm),
        thrust_to_weight=float(tw),
        rotor_inertia=float(j_r),
        fov_half_angle_deg=float(fov),
        tilt_deg=float(tilt),
        kappa_m=float(kappa),
        speed_min_fraction=float(smin),
        torque_margin=float(margin),
        corner=corner,
        speed_max=float(_speed_max(arm, jitter) if speed_max is None else speed_max),
    )


def family_specs(seed: int = DEFAULT_SEED) -> list[FamilySpec]:
    """The family's designs: eight Latin-hypercube samples, then the corner cases.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same family.

    Returns
    -------
    list of FamilySpec
        Eleven, quadrotors and hexarotors alternating among the sampled eight.
    """
    rng = np.random.default_rng(seed)

    def lhs(name: str, log: bool = False) -> np.ndarray:
        lo, hi = RANGES[name]
        u = (rng.permutation(_N_SAMPLED) + rng.uniform(size=_N_SAMPLED)) / _N_SAMPLED
        if log:
            return np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))
        return lo + u * (hi - lo)

    cols = {name: lhs(name, log=name == "rotor_inertia") for name in RANGES if name != "tilt_deg"}
    n_hex = _N_SAMPLED // 2
    lo, hi = RANGES["tilt_deg"]
    tilts = np.clip(rng.permutation(np.linspace(lo, hi, n_hex)) + rng.uniform(-1.0, 1.0, n_hex), lo, hi)
    jitter = rng.uniform(0.9, 1.1, _N_SAMPLED + 3)
    specs = []
    for i in range(_N_SAMPLED):
        kind = FamilyKind.QUAD_X if i % 2 == 0 else FamilyKind.HEX_TILTED
        tilt = float(tilts[i // 2]) if kind is FamilyKind.HEX_TILTED else 0.0
        specs.append(
            _spec(
                kind,
                cols["mass_kg"][i],
                cols["arm_m"][i],
                cols["thrust_to_weight"][i],
                cols["rotor_inertia"][i],
                cols["fov_half_angle_deg"][i],
                tilt,
                cols["kappa_m"][i],
                cols["speed_min_fraction"][i],
                cols["torque_margin"][i],
                jitter[i],
            )
        )
    quad, hex_ = FamilyKind.QUAD_X, FamilyKind.HEX_TILTED
    specs += [
        _spec(
            quad,
            0.6,
            0.15,
            2.2,
            1e-4,
            40.0,
            0.0,
            0.015,
            0.07,
            1.3,
            jitter[8],
            corner="slowest motors: J_r 1e-4 on a light vehicle",
        ),
        _spec(
            hex_,
            3.0,
            0.3,
            1.8,
            6e-5,
            40.0,
            30.0,
            0.017,
            0.08,
            1.3,
            jitter[9],
            corner="heavy hexarotor at thrust-to-weight 1.8",
        ),
        # fast motors: the lightest rotor, the most drag (kappa 0.02 m) and torque margin (1.6), and a
        # larger, slower propeller than the size rule gives (the time constant J_r w / (2 kappa f) falls with w)
        _spec(
            quad,
            0.5,
            0.1,
            3.5,
            1e-5,
            42.0,
            0.0,
            0.02,
            0.06,
            1.6,
            jitter[10],
            corner="small quadrotor with fast motors",
            speed_max=900.0,
        ),
    ]
    names = [s.name for s in specs]
    assert len(set(names)) == len(names), names  # readable names must stay unique
    return specs


def _inertia(mass: float, arm: float) -> list[float]:
    """Diagonal inertia, kg m^2: a rotor ring (any n >= 3 evenly spaced) and a central sphere."""
    ring = _RING_MASS_FRACTION * mass
    body = (1.0 - _RING_MASS_FRACTION) * mass * 0.4 * (_BODY_RADIUS_PER_ARM * arm) ** 2
    return [ring * arm**2 / 2 + body, ring * arm**2 / 2 + body, ring * arm**2 + body]


def _rotors(spec: FamilySpec) -> list[dict]:
    if spec.kind is FamilyKind.QUAD_X:  # quad_x's order: front-left, rear-left, rear-right, front-right
        d = spec.arm_m / math.sqrt(2.0)
        return [
            {"position": [sx * d, sy * d, 0.0], "axis": [0.0, 0.0, 1.0], "spin": s}
            for sx, sy, s in ((1, 1, 1), (-1, 1, -1), (-1, -1, 1), (1, -1, -1))
        ]
    beta = math.radians(spec.tilt_deg)
    rotors = []
    for k in range(6):
        ang = math.pi / 3 * k
        side = 1 if k % 2 == 0 else -1  # tilt side; the spin follows it
        tangent = np.array([-math.sin(ang), math.cos(ang), 0.0])
        axis = np.array([0.0, 0.0, math.cos(beta)]) + side * math.sin(beta) * tangent
        rotors.append(
            {
                "position": [spec.arm_m * math.cos(ang), spec.arm_m * math.sin(ang), 0.0],
                "axis": [float(v) for v in axis],
                "spin": side,
            }
        )
    return rotors


def platform_dict(spec: FamilySpec) -> dict:
    """The platform-file mapping of ``spec`` (keys of ``docs/formats.md``)."""
    cos_tilt = math.cos(math.radians(spec.tilt_deg))
    # all rotors at speed_max give a purely vertical force (the tilts and drag moments cancel)
    f_max = spec.thrust_to_weight * spec.mass_kg * _GRAVITY / (spec.n_rotors * cos_tilt)
    c_f = f_max / spec.speed_max**2
    c_tau = spec.kappa_m * c_f
    cam = CameraIntrinsics.from_fov(math.radians(spec.fov_half_angle_deg))
    return {
        "name": spec.name,
        "mass": spec.mass_kg,
        "inertia": _inertia(spec.mass_kg, spec.arm_m),
        "gravity": _GRAVITY,
        "propeller": {
            "thrust_coefficient": c_f,
            "drag_coefficient": c_tau,
            "rotor_inertia": spec.rotor_inertia,
            "speed_min": spec.speed_min_fraction * spec.speed_max,
            "speed_max": spec.speed_max,
            "torque_min": 0.0,
            "torque_max": spec.torque_margin * c_tau * spec.speed_max**2,
        },
        "rotors": _rotors(spec),
        "sensor": {
            "position": [0.0, 0.0, -0.05],
            "rotation_rpy_deg": [180.0, 0.0, 0.0],  # looks straight down
            "fov_half_angle_deg": spec.fov_half_angle_deg,
            "intrinsics": {
                "width": cam.width,
                "height": cam.height,
                "fx": cam.fx,
                "fy": cam.fy,
                "cx": cam.cx,
                "cy": cam.cy,
            },
        },
    }


def build_platform(spec: FamilySpec) -> Platform:
    """``Platform.from_dict`` of :func:`platform_dict` (validated like a file)."""
    return Platform.from_dict(platform_dict(spec), source=f"family:{spec.name}")


def platform_family(seed: int = DEFAULT_SEED) -> list[Platform]:
    """The platforms of :func:`family_specs`, in the same order."""
    return [build_platform(s) for s in family_specs(seed)]


def agility_table(platforms: list[Platform]) -> str:
    """Markdown table of the agility figures (the one in this module's docstring).

    Per-rotor figures are the slowest rotor's (all rotors of a family member are alike).
    """
    rows = [
        "| platform | n | T/W | J_r [kg m^2] | thrust rate at hover [N/s] | motor time constant [s] "
        "| hover to max thrust [s] | roll / pitch / yaw acc [rad/s^2] | tilt 30 deg [s] "
        "| horizontal acc tilted / level [m/s^2] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in platforms:
        a = Agility.from_platform(p)
        roll, pitch, yaw = a.angular_acc_radps2
        rows.append(
            f"| {p.name} | {p.n_rotors} | {a.thrust_to_weight:.3g} | {float(np.max(p.rotor_inertias)):.2g} "
            f"| {float(np.max(a.gamma_dot_min_nps)):+.3g} .. {float(np.min(a.gamma_dot_max_nps)):+.3g} "
            f"| {float(np.max(a.motor_time_constant_s)):.3g} | {float(np.max(a.ramp_to_max_thrust_s)):.3g} "
            f"| {roll:.3g} / {pitch:.3g} / {yaw:.3g} | {a.tilt_time_s:.3g} "
            f"| {a.max_horizontal_acc_tilted_mps2:.3g} / {a.max_horizontal_acc_level_mps2:.3g} |"
        )
    return "\n".join(rows)


if __name__ == "__main__":  # print the table: python tests/platform_family.py
    print(agility_table(platform_family()))
