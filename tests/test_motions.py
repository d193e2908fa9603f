"""Tests of the analytic feature motions (pnmpc.sim.motions)."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from pnmpc.errors import ScenarioError
from pnmpc.sim.motions import (
    DEFAULT_RAMP_TIME_S,
    BackAndForthMotion,
    CircleMotion,
    FigureEightMotion,
    MotionConfigError,
    MotionType,
    StaticMotion,
    motion_from_spec,
)

H = 1e-6  # s, central-difference step


def central_difference(motion, t):
    return (motion.state(t + H)[:3] - motion.state(t - H)[:3]) / (2.0 * H)


def assert_velocity_is_derivative(motion, t):
    # Truncation error ~ H^2 |jerk| / 6 and round-off ~ 1e-16 |M| / H: both far
    # below 1e-6 m/s for these motions.
    assert_allclose(motion.state(t)[3:], central_difference(motion, t), atol=1e-6, rtol=1e-6)


times = st.floats(min_value=-5.0, max_value=60.0, allow_nan=False)
speeds = st.floats(min_value=0.05, max_value=5.0)
coords = st.lists(st.floats(min_value=-5.0, max_value=5.0), min_size=3, max_size=3)


# --------------------------------------------------------------------- derivatives
@settings(max_examples=60, deadline=None)
@given(t=times, v0=speeds, v1=speeds, ramp=st.floats(min_value=0.0, max_value=30.0))
@example(t=1.0, v0=1.0, v1=0.5, ramp=5e-324)  # a denormal ramp once underflowed to v = v0
def test_back_and_forth_velocity_is_exact_derivative(t, v0, v1, ramp):
    # At the end of the ramp the acceleration jumps (linear speed ramp), so a
    # central difference straddling it is only O(H) accurate.
    assume(abs(t - ramp) > 10 * H)
    m = BackAndForthMotion([0.0, 0.0, 1.0], [2.0, -1.0, 0.5], v0, v1, ramp)
    assert_velocity_is_derivative(m, t)


@settings(max_examples=60, deadline=None)
@given(
    t=times,
    center=coords,
    radius=st.floats(min_value=0.1, max_value=5.0),
    v=speeds,
    phase=st.floats(min_value=-7.0, max_value=7.0),
)
def test_circle_velocity_is_exact_derivative(t, center, radius, v, phase):
    assert_velocity_is_derivative(CircleMotion(center, radius, v, phase), t)


@settings(max_examples=60, deadline=None)
@given(
    t=times,
    center=coords,
    size=st.floats(min_value=0.1, max_value=5.0),
    period=st.floats(min_value=1.0, max_value=30.0),
)
def test_figure_eight_velocity_is_exact_derivative(t, center, size, period):
    assert_velocity_is_derivative(FigureEightMotion(center, size, period), t)


def test_static_motion_and_vector_times():
    m = StaticMotion([1.0, -2.0, 0.5])
    assert_allclose(m.state(3.0), [1.0, -2.0, 0.5, 0.0, 0.0, 0.0], atol=0.0)
    out = m.state(np.linspace(0.0, 1.0, 5))
    assert out.shape == (5, 6)
    assert_allclose(out, np.tile([1.0, -2.0, 0.5, 0.0, 0.0, 0.0], (5, 1)), atol=0.0)
    assert m.motion_type is MotionType.STATIC


# --------------------------------------------------------------------- back and forth
def test_back_and_forth_stays_on_segment_and_reaches_both_ends():
    start, end = np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    m = BackAndForthMotion(start, end, 0.3, 3.0)
    assert m.ramp_time_s == DEFAULT_RAMP_TIME_S == 20.0
    t = np.arange(0.0, 40.0, 1e-3)
    pos = m.state(t)[:, :3]
    e = (end - start) / 2.0
    s = (pos - start) @ e
    off_line = np.linalg.norm(pos - start - s[:, None] * e, axis=1)
    assert np.max(off_line) < 1e-12
    assert s.min() >= -1e-12 and s.max() <= 2.0 + 1e-12
    # Phase steps of <= 3e-3 rad put the sample within 1e-5 m of each turn-around.
    assert s.max() > 2.0 - 1e-4
    assert s[t > 25.0].min() < 1e-4  # and it comes back to start
    assert_allclose(m.state(0.0), [0, 0, 0, 0, 0, 0], atol=1e-15)  # starts at rest at start


def test_back_and_forth_peak_speed_follows_ramp():
    m = BackAndForthMotion([0.0, 0.0, 0.0], [0.0, 2.0, 0.0], 0.3, 3.0, ramp_time_s=10.0)
    t = np.arange(10.0, 14.0, 1e-4)  # 6 strokes after the ramp
    speed = np.linalg.norm(m.state(t)[:, 3:], axis=1)
    assert_allclose(speed.max(), 3.0, rtol=0.02)
    assert speed.max() <= 3.0 + 1e-12
    # During the ramp the speed never exceeds the envelope v(t), and the first
    # stroke (slow, L / v0 ~ 6.7 s long) peaks near v(t) at that time.
    t = np.arange(0.0, 10.0, 1e-3)
    speed = np.linalg.norm(m.state(t)[:, 3:], axis=1)
    assert np.all(speed <= m.speed_envelope(t) + 1e-12)
    assert_allclose(m.speed_envelope([0.0, 5.0, 10.0, 50.0]), [0.3, 1.65, 3.0, 3.0], rtol=1e-12)
    # A zero-length ramp means speed_end throughout.
    m0 = BackAndForthMotion([0.0, 0.0, 0.0], [0.0, 2.0, 0.0], 0.3, 3.0, ramp_time_s=0.0)
    assert_allclose(m0.speed_envelope([-1.0, 0.0, 5.0]), 3.0, rtol=1e-15)


def test_back_and_forth_accelerations_are_finite_at_turnarounds():
    # s = L (1 - cos phase) / 2 gives s_ddot = cos(phase) 2 v^2 / L + sin(phase) v_dot:
    # bounded, no impulse at the turn-arounds. Checked by finite differences
    # of the exact velocity over a whole run.
    m = BackAndForthMotion([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], 0.3, 3.0)
    t = np.arange(0.0, 40.0, 1e-3)
    acc = np.diff(m.state(t)[:, 3], axis=0) / 1e-3
    # Peak |a| of s = L(1-cos)/2 at speed v is 2 v^2 / L = 9 m/s^2 (+ ramp term 0.135).
    assert np.max(np.abs(acc)) < 9.0 * 1.02 + 0.135


# --------------------------------------------------------------------- circle, eight
def test_circle_radius_speed_and_direction_exact():
    c = np.array([1.0, -1.0, 0.7])
    m = CircleMotion(c, radius=1.5, speed_mps=2.0, phase0=0.3)
    x = m.state(np.linspace(0.0, 20.0, 1001))
    rel = x[:, :3] - c
    assert_allclose(np.linalg.norm(rel[:, :2], axis=1), 1.5, rtol=1e-12)
    assert_allclose(rel[:, 2], 0.0, atol=1e-15)
    assert_allclose(np.linalg.norm(x[:, 3:], axis=1), 2.0, rtol=1e-12)
    # Counter-clockwise seen from +z: (M - c) x M_dot points up with |.| = r v.
    assert_allclose(np.cross(rel, x[:, 3:])[:, 2], 1.5 * 2.0, rtol=1e-12)
    assert_allclose(m.state(0.0)[:3], c + 1.5 * np.array([math.cos(0.3), math.sin(0.3), 0.0]), atol=1e-15)


def test_figure_eight_key_points():
    m = FigureEightMotion([0.5, 0.0, 1.0], size=2.0, period_s=8.0)
    w = 2.0 * math.pi / 8.0
    assert_allclose(m.state(0.0), [0.5, 0.0, 1.0, 2.0 * w, 2.0 * w, 0.0], atol=1e-15)
    assert_allclose(m.state(2.0)[:3], [2.5, 0.0, 1.0], atol=1e-12)  # x extreme at T/4
    assert_allclose(m.state(1.0)[:3], [0.5 + 2.0 * math.sin(math.pi / 4), 1.0, 1.0], atol=1e-12)
    assert_allclose(m.state(8.0), m.state(0.0), atol=1e-12)  # periodic


# --------------------------------------------------------------------- spec parsing
WHERE = "scenario.yaml: features[0]"


def test_motion_from_spec_builds_each_type():
    m = motion_from_spec(
        {
            "motion": "back_and_forth",
            "start": [0, 0, 0],
            "end": [2, 0, 0],
            "speed_start_mps": 0.3,
            "speed_end_mps": 3.0,
        },
        WHERE,
    )
    assert m == BackAndForthMotion((0, 0, 0), (2, 0, 0), 0.3, 3.0, 20.0)
    m = motion_from_spec(
        {
            "motion": "back_and_forth",
            "start": [0, 0, 0],
            "end": [2, 0, 0],
            "speed_start_mps": 0.3,
            "speed_end_mps": 3.0,
            "ramp_time_s": 5,
        },
        WHERE,
    )
    assert m.ramp_time_s == 5.0
    m = motion_from_spec({"motion": "static", "position": [1, 2, 3]}, WHERE)
    assert m == StaticMotion((1.0, 2.0, 3.0))
    m = motion_from_spec(
        {"motion": "circle", "center": [0, 0, 0], "radius": 1, "speed_mps": 0.5, "phase_deg": 90}, WHERE
    )
    assert isinstance(m, CircleMotion)
    assert_allclose(m.phase0, math.pi / 2, rtol=1e-15)
    m = motion_from_spec({"motion": "figure_eight", "center": [0, 0, 0], "size": 1, "period_s": 10}, WHERE)
    assert m == FigureEightMotion((0.0, 0.0, 0.0), 1.0, 10.0)


BASE = {"motion": "circle", "center": [0, 0, 0], "radius": 1.0, "speed_mps": 0.5}


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ({"motion": "spiral"}, ["'spiral'", "static", "back_and_forth", "circle", "figure_eight"]),
        ({"center": [0, 0, 0]}, ["'motion'", "static", "figure_eight"]),
        ({"motion": "circle", "center": [0, 0, 0], "speed_mps": 1.0}, ["'radius'", "required"]),
        ({**BASE, "colour": "red"}, ["'colour'", "allowed", "phase_deg"]),
        ({**BASE, "ramp_time_s": 3}, ["'ramp_time_s'", "allowed"]),
        ({**BASE, "center": [0, 0]}, ["'center'", "3 numbers"]),
        ({**BASE, "center": "origin"}, ["'center'", "3 numbers"]),
        ({**BASE, "center": [0, "a", 0]}, ["'center[1]'", "a number in [-1000, 1000] m", "'a'"]),
        ({**BASE, "radius": 0.0}, ["'radius'", "[0.001, 1000] m", "got 0.0"]),
        ({**BASE, "radius": -1.0}, ["'radius'", "[0.001, 1000] m", "got -1.0"]),
        ({**BASE, "speed_mps": 0}, ["'speed_mps'", "(0, 100] m/s", "got 0"]),
        ({**BASE, "radius": True}, ["'radius'", "number"]),
        (
            {"motion": "figure_eight", "center": [0, 0, 0], "size": 1, "period_s": -2},
            ["'period_s'", "[0.01, 3600] s", "got -2"],
        ),
        (
            {
                "motion": "back_and_forth",
                "start": [1, 1, 1],
                "end": [1, 1, 1],
                "speed_start_mps": 1,
                "speed_end_mps": 2,
            },
            ["'start'", "'end'", "differ"],
        ),
        (
            {
                "motion": "back_and_forth",
                "start": [0, 0, 0],
                "end": [1, 1, 1],
                "speed_start_mps": -1,
                "speed_end_mps": 2,
            },
            ["'speed_start_mps'", "(0, 100] m/s"],
        ),
        (
            {
                "motion": "back_and_forth",
                "start": [0, 0, 0],
                "end": [1, 1, 1],
                "speed_start_mps": 1,
                "speed_end_mps": 2,
                "ramp_time_s": -1,
            },
            ["'ramp_time_s'", "[0, 3600] s"],
        ),
        ({"motion": "static", "position": [0, 0, float("nan")]}, ["'position[2]'", "finite"]),
        ([1, 2, 3], ["mapping"]),
    ],
)
def test_motion_from_spec_errors_name_where_key_and_allowed(spec, expected):
    with pytest.raises(ScenarioError) as info:
        motion_from_spec(spec, WHERE)
    msg = str(info.value)
    assert msg.startswith(WHERE + ":")
    for fragment in expected:
        assert fragment in msg, (fragment, msg)


def test_direct_construction_validates_with_typed_error():
    with pytest.raises(MotionConfigError, match=r"CircleMotion\.radius: must be in \[0\.001, 1000\] m, got -1\.0"):
        CircleMotion([0, 0, 0], -1.0, 1.0)
    with pytest.raises(ValueError):  # MotionConfigError is a ValueError
        BackAndForthMotion([0, 0, 0], [0, 0, 0], 1.0, 1.0)


def test_motion_type_values():
    assert [m.value for m in MotionType] == ["static", "back_and_forth", "circle", "figure_eight"]


@pytest.mark.parametrize(
    "entry, message",
    [
        (
            "{motion: circle, center: [0, 0, 0], radus: 1.0, speed_mps: 0.5}",
            "key 'features[0].radus': unknown key for motion 'circle'",
        ),
        (
            "{motion: circle, center: [0, 0, 0], speed_mps: 0.5}",
            "key 'features[0].radius': missing for motion 'circle'",
        ),
        ("{center: [0, 0, 0]}", "key 'features[0].motion': missing (allowed: static,"),
    ],
)
def test_a_motions_key_is_named_as_every_other_key_of_the_file(entry, message):
    from pnmpc.errors import ScenarioError
    from pnmpc.sim import Scenario

    text = (resources.files("pnmpc") / "scenarios" / "flight.yaml").read_text()
    lines = [ln if not ln.lstrip().startswith("- {motion:") else f"  - {entry}" for ln in text.splitlines()]
    with pytest.raises(ScenarioError) as info:
        Scenario.from_yaml_text("\n".join(lines), source="s.yaml")
    assert str(info.value).startswith("s.yaml: " + message), str(info.value)
