"""The platform family of ``tests/platform_family.py`` (issue 10, item 4).

Each member must load through the file validation, hover within its thrust
limits, show the thrust-to-weight it was designed for and the rank of its
airframe; the family must span the stated ranges.  The measured values come
from the built platforms, not from the generator's records.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import platform_family as family
from pnmpc import Platform
from pnmpc.agility import Agility

SPECS = family.family_specs()
IDS = [s.name for s in SPECS]


@pytest.fixture(scope="module")
def built(platform_family):
    return dict(zip(IDS, platform_family))


def test_family_is_large_deterministic_and_mixed(platform_family):
    assert len(platform_family) >= 8
    assert [p.name for p in platform_family] == IDS
    assert len(set(IDS)) == len(IDS)
    kinds = [s.kind for s in SPECS]
    assert kinds.count(family.FamilyKind.QUAD_X) >= 4 and kinds.count(family.FamilyKind.HEX_TILTED) >= 4
    # same seed, same family (bit for bit); another seed, another family
    again = family.platform_family()
    assert [p.fingerprint() for p in again] == [p.fingerprint() for p in platform_family]
    other = family.family_specs(seed=family.DEFAULT_SEED + 1)
    assert [s.mass_kg for s in other[:8]] != [s.mass_kg for s in SPECS[:8]]
    # a distinct name per platform: the solver cache and the logs tell them apart
    assert all(name.startswith("fam_") for name in IDS)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_member_loads_and_hovers_within_its_limits(spec, built):
    p = built[spec.name]
    assert isinstance(p, Platform) and p.source == f"family:{spec.name}"
    # the same mapping through the file path of validation gives the same platform
    assert Platform.from_dict(family.platform_dict(spec)) == p
    G = p.allocation_matrix()
    gamma = p.hover_thrusts()
    lo, hi = p.thrust_bounds
    assert_allclose(G @ gamma, [0, 0, p.weight, 0, 0, 0], rtol=0, atol=1e-9 * p.weight)
    assert np.all(gamma >= lo) and np.all(gamma <= hi)
    # comfortably inside: hover at 1/(T/W) of the maximum, far above the minimum
    assert np.all(gamma > 5 * lo) and np.all(gamma < 0.6 * hi)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_member_thrust_to_weight_and_rank(spec, built):
    p = built[spec.name]
    assert_allclose(p.thrust_to_weight(), spec.thrust_to_weight, rtol=0.02)
    assert p.allocation_rank() == (4 if spec.kind is family.FamilyKind.QUAD_X else 6)
    assert p.n_rotors == spec.n_rotors


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_member_is_physically_consistent(spec, built):
    p = built[spec.name]
    props = [r.propeller for r in p.rotors]
    for prop in props:
        assert 0.01 - 1e-12 <= prop.kappa <= 0.02 + 1e-12
        assert prop.torque_max >= 1.2 * prop.drag_coefficient * prop.speed_max**2 * (1 - 1e-12)
        assert prop.torque_min == 0.0
        assert 0.05 - 1e-12 <= prop.speed_min / prop.speed_max <= 0.10 + 1e-12
        assert prop.speed_upper == prop.speed_max  # speed_max is reachable, not torque-limited
        assert 1e-5 * (1 - 1e-12) <= prop.rotor_inertia <= 1e-4 * (1 + 1e-12)
    # inertia: principal axes along the body axes, J_zz between J_xx and J_xx + J_yy
    J = p.inertia
    assert_allclose(J, np.diag(np.diag(J)), atol=0)
    assert J[0, 0] == J[1, 1] and J[0, 0] < J[2, 2] <= J[0, 0] + J[1, 1]
    # the ring of rotors alone (45 % of the mass at the arm) bounds J_xx from below
    assert J[0, 0] >= 0.45 * p.mass * spec.arm_m**2 / 2
    # camera: looks down, intrinsics whose inscribed cone is the FoV
    s = p.sensor
    assert_allclose(s.optical_axis, [0, 0, -1], atol=1e-12)
    k = s.intrinsics
    assert k is not None
    assert_allclose(math.atan((min(k.width, k.height) / 2) / k.fx), s.fov_half_angle, rtol=1e-12)
    assert k.fx == k.fy and (k.cx, k.cy) == (k.width / 2, k.height / 2)


def _measured(p: Platform) -> dict[str, float]:
    prop = p.rotors[0].propeller
    tilt = max(math.degrees(math.acos(min(r.axis[2], 1.0))) for r in p.rotors)
    return {
        "mass_kg": p.mass,
        "arm_m": float(np.mean([np.linalg.norm(r.position) for r in p.rotors])),
        "thrust_to_weight": p.thrust_to_weight(),
        "rotor_inertia": prop.rotor_inertia,
        "fov_half_angle_deg": math.degrees(p.sensor.fov_half_angle),
        "tilt_deg": tilt,
        "kappa_m": prop.kappa,
        "speed_min_fraction": prop.speed_min / prop.speed_max,
        "torque_margin": prop.torque_max / (prop.drag_coefficient * prop.speed_max**2),
    }


def test_family_spans_the_ranges(platform_family):
    measured = [_measured(p) for p in platform_family]
    for key, (lo, hi) in family.RANGES.items():
        values = [m[key] for m, p in zip(measured, platform_family) if key != "tilt_deg" or p.allocation_rank() == 6]
        assert min(values) >= lo * (1 - 1e-9) and max(values) <= hi * (1 + 1e-9), (key, values)
        coverage = (max(values) - min(values)) / (hi - lo)
        assert coverage >= 0.7, (key, coverage, values)


def test_corner_cases_are_in(platform_family):
    by_name = {p.name: p for p in platform_family}
    corners = [s for s in SPECS if s.corner]
    assert len(corners) == 3
    slow, heavy, small = corners
    p = by_name[slow.name]
    assert p.rotor_inertias.max() == 1e-4 and p.mass <= 0.7
    p = by_name[heavy.name]
    assert p.allocation_rank() == 6 and p.mass == 3.0
    assert_allclose(p.thrust_to_weight(), 1.8, rtol=1e-6)
    p = by_name[small.name]
    assert p.allocation_rank() == 4 and p.mass == 0.5 and p.rotor_inertias.max() == 1e-5
    # the slowest motors are the slowest of the family; the small quad's are faster than the median
    tc = {n: float(np.max(Agility.from_platform(q).motor_time_constant_s)) for n, q in by_name.items()}
    assert max(tc, key=tc.get) == slow.name
    assert tc[small.name] < np.median(list(tc.values()))


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_member_agility_is_sane(spec, built):
    p = built[spec.name]
    a = Agility.from_platform(p)
    g = p.gravity
    assert np.all(a.gamma_dot_min_nps < 0) and np.all(a.gamma_dot_max_nps > 0)
    assert np.all(np.isfinite(a.ramp_to_max_thrust_s)) and np.all(a.ramp_to_max_thrust_s > 0)
    assert np.all(a.angular_acc_radps2 > 0) and math.isfinite(a.tilt_time_s)
    assert a.tilt_time_s > 2 * math.sqrt(math.radians(30) / a.angular_acc_radps2[0])
    tw = p.thrust_to_weight()
    assert a.max_horizontal_acc_tilted_mps2 >= g * math.sqrt(tw**2 - 1) * (1 - 1e-9)
    if spec.kind is family.FamilyKind.QUAD_X:
        assert_allclose(a.max_horizontal_acc_tilted_mps2, g * math.sqrt(tw**2 - 1), rtol=1e-9)
        assert a.max_horizontal_acc_level_mps2 == 0.0
    else:
        assert a.max_horizontal_acc_level_mps2 > 0.5


def test_docstring_table_is_current(platform_family):
    assert family.agility_table(platform_family) in family.__doc__
