"""Shared inputs of the parser tests: a minimal valid scenario and helpers to break it."""

from __future__ import annotations

import copy
from importlib import resources

PRESETS = resources.files("pnmpc") / "presets"
SCENARIOS = resources.files("pnmpc") / "scenarios"
MAX_MESSAGE = 400  # characters: a message never grows with the size of the bad value

SCENARIO_BASE = {
    "name": "unit",
    "platform": "quad_x",
    "duration_s": 2.0,
    "control_rate_hz": 200,
    "camera": {"rate_hz": 60, "latency_s": 0.0, "pixel_noise": 0.5},
    "features": [
        {"motion": "back_and_forth", "start": [0, 0, 0], "end": [2, 0, 0], "speed_start_mps": 0.3, "speed_end_mps": 3.0}
    ],
    "reference": {"type": "follow_feature", "offset": [0, 0, 1.5]},
    "controller": {"horizon_steps": 20, "horizon_s": 1.0},
}


def scenario_dict() -> dict:
    """A fresh copy of :data:`SCENARIO_BASE`."""
    return copy.deepcopy(SCENARIO_BASE)


def set_path(data, path, value):
    """``data[path[0]][path[1]]... = value``; returns ``data``."""
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


def short_one_line(message: str) -> None:
    """Assert that an error message is one line of bounded length."""
    assert "\n" not in message, message
    assert len(message) <= MAX_MESSAGE, (len(message), message[:200])
