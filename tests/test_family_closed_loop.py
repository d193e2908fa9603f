"""The built-in scenarios, with and without perception, on platforms nobody tuned for.

Issue #10's items 2 and 3 on the family of ``tests/platform_family.py`` (eight
Latin-hypercube platforms and three corner cases: X quadrotors and tilted
hexarotors, 0.5-3 kg, thrust-to-weight 1.8-3.5, rotor inertia 1e-5 to 1e-4
kg m^2, FoV 35-45 deg).  Each platform flies shortened versions of the three
paper scenarios' motions and references with the *scenario defaults* of the
controller (``ControllerConfig()``: N = 20 over 1 s, lengthened to the motors'
time constant; nothing tuned per platform), with the FoV constraint and
without it (the ablation).  Asserted for every run, from what the controller
*commanded* (not what the plant applied):

* it runs to the end (no divergence) and stays upright (tilt <= 65 deg; the
  tilt limit is 57 deg) and close to its reference (3-D RMS <= 0.6 m, never
  more than 1.5 m away);
* every commanded torque is finite and inside ``[torque_min, torque_max]``,
  and no plan asked for one outside it by more than 1 % of ``torque_max``;
* with perception, wherever the platform can physically follow the marker
  (:func:`pnmpc.agility.check_scenario` finds its acceleration within the
  platform's, and the platform tilts 30 deg within ``TILT_TIME_FOLLOWS_S``),
  the marker stays in view after the first 0.5 s (``c_beta >= cos(alpha) - 0.02``).

One solver per platform and perception setting (22 builds from an empty cache).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import platform_family
from pnmpc.agility import Agility, check_scenario
from pnmpc.sim import BackAndForthMotion, Scenario, simulate
from pnmpc.sim.scenario import ControllerConfig

pytestmark = pytest.mark.family

# A platform whose 30 deg tilt takes longer than this cannot turn with a marker that
# reverses at 2.5 m/s within 2 m (about 0.8 s from full speed to full speed back).
TILT_TIME_FOLLOWS_S = 0.4
MAX_TILT_DEG = 65.0
MAX_RMS_M = 0.6
MAX_DISTANCE_M = 1.5

FAMILY = platform_family.platform_family()


def _short(name: str) -> Scenario:
    sc = Scenario.load(name)
    if name == "increasing-speed":  # the ramp compressed into 4 s, 1.5 to 2.5 m/s (peak ~6 m/s^2)
        motion = BackAndForthMotion((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 1.5, 2.5, 4.0)
        sc = dataclasses.replace(sc, duration_s=4.0, features=(motion,))
    else:
        sc = sc.with_overrides(duration=4.0)
    return dataclasses.replace(sc, controller=ControllerConfig())


SCENARIOS = {name: _short(name) for name in ("increasing-speed", "circle-hover", "flight")}
_RUNS: dict = {}


def _run(platform, scenario_name: str, perception: bool):
    key = (platform.name, scenario_name, perception)
    if key not in _RUNS:
        sc = SCENARIOS[scenario_name].with_overrides(platform=platform, perception=perception)
        _RUNS[key] = simulate(sc, progress=False, plots=False)
    return _RUNS[key]


CASES = [
    pytest.param(
        p,
        s,
        perception,
        id=f"{p.name}-{s}-{'fov' if perception else 'ablation'}",
        marks=pytest.mark.xdist_group(p.name),
    )
    for p in FAMILY
    for s in SCENARIOS
    for perception in (True, False)
]


@pytest.mark.parametrize("platform, scenario_name, perception", CASES)
def test_the_vehicle_is_never_lost_and_every_command_respects_the_motors(platform, scenario_name, perception):
    run = _run(platform, scenario_name, perception)
    log, s = run.log, run.summary
    assert s["status"] == "completed"
    assert len(log["t"]) == run.scenario.n_steps
    n = platform.n_rotors
    cmd = np.column_stack([log[f"tau_cmd{i + 1}"] for i in range(n)])
    t_lo, t_hi = platform.torque_bounds
    assert np.all(np.isfinite(cmd))
    assert np.all(cmd >= t_lo - 1e-12) and np.all(cmd <= t_hi + 1e-12)
    assert s["torque_command_outside_steps"] == 0, s["torque_command_max_excess_Nm"]
    tilt = np.degrees(np.arccos(np.clip(np.cos(log["roll"]) * np.cos(log["pitch"]), -1.0, 1.0)))
    assert tilt.max() <= MAX_TILT_DEG
    p = run.position
    gap = np.linalg.norm(p - run.reference_position, axis=1)
    assert math.sqrt(np.mean(gap**2)) <= MAX_RMS_M
    assert gap.max() <= MAX_DISTANCE_M


def _can_follow(scenario: Scenario) -> bool:
    agility = Agility.from_platform(scenario.platform)
    return check_scenario(scenario, agility) is None and agility.tilt_time_s <= TILT_TIME_FOLLOWS_S


@pytest.mark.parametrize(
    "platform", [pytest.param(p, id=p.name, marks=pytest.mark.xdist_group(p.name)) for p in FAMILY]
)
@pytest.mark.parametrize("scenario_name", list(SCENARIOS))
def test_the_marker_stays_in_view_where_the_platform_can_follow_it(platform, scenario_name):
    sc = SCENARIOS[scenario_name].with_overrides(platform=platform)
    if not _can_follow(sc):
        pytest.skip(f"{platform.name} cannot follow the {scenario_name} marker (pnmpc.agility)")
    run = _run(platform, scenario_name, True)
    cos_alpha = platform.sensor.cos_fov
    assert run.summary["min_c_beta_after_settle"] >= cos_alpha - 0.02
