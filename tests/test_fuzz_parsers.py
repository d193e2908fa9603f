"""Fuzzing of the platform and scenario parsers (issue 11, class 8).

Random bytes, random text, random YAML documents, presets and scenarios with
one value replaced by junk, and numbers at the ends of their ranges: each must
give a valid object or a typed :class:`pnmpc.PnmpcError` with a short one-line
message, within a deadline; never another exception, a hang or a blow-up.

``PNMPC_FUZZ_SCALE=20 PNMPC_FUZZ_RANDOM=1 pytest tests/test_fuzz_parsers.py``
runs 20 times more examples from random seeds (the default is reproducible).
"""

from __future__ import annotations

import copy
import math
import os
import time
from datetime import timedelta

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from input_cases import PRESETS, SCENARIOS, scenario_dict, set_path, short_one_line
from pnmpc import Platform, PnmpcError
from pnmpc.sim import Scenario

_FUZZ_SCALE = float(os.environ.get("PNMPC_FUZZ_SCALE", "1"))


def fuzz(examples: int):
    """Hypothesis settings of the fuzz tests: a 5 s deadline per example, reproducible by default."""
    return settings(
        max_examples=max(1, int(examples * _FUZZ_SCALE)),
        deadline=timedelta(seconds=5),
        suppress_health_check=list(HealthCheck),
        derandomize=not os.environ.get("PNMPC_FUZZ_RANDOM"),
    )


def typed_or_valid(fn, *args, kind=(Platform, Scenario)):
    """Call ``fn``: a valid object or a PnmpcError with a short one-line message; anything else fails."""
    t0 = time.perf_counter()
    try:
        result = fn(*args)
    except PnmpcError as exc:
        short_one_line(str(exc))
        result = None
    else:
        assert isinstance(result, kind)
    assert time.perf_counter() - t0 < 5.0
    return result


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**600), max_value=10**600),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30),
    st.sampled_from(
        [
            "quad_x",
            "hex_tilted",
            "static",
            "circle",
            "hover",
            "follow_feature",
            "constant",
            "motor_torque",
            "1e308",
            "-0",
            ".nan",
            "~",
            "",
            "features",
            "rotors",
        ]
    ),
)
junk = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=5), st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=20,
)
documents = st.dictionaries(
    st.sampled_from(
        [
            "name",
            "mass",
            "inertia",
            "gravity",
            "propeller",
            "rotors",
            "sensor",
            "platform",
            "duration_s",
            "control_rate_hz",
            "features",
            "reference",
            "controller",
            "camera",
            "plant",
            "predictor",
            "initial",
            "seed",
            "other",
        ]
    ),
    junk,
    max_size=8,
)


def dump(data) -> str:
    try:
        return yaml.safe_dump(data, allow_unicode=True)
    except (yaml.YAMLError, ValueError, OverflowError):
        return "{}"


@fuzz(150)
@given(data=st.binary(max_size=400))
def test_fuzz_random_bytes(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("bytes")
    path = folder / "random.yaml"
    path.write_bytes(data)
    typed_or_valid(Platform.from_yaml, path)
    typed_or_valid(Scenario.load, path)
    typed_or_valid(Platform.from_yaml_text, data)
    typed_or_valid(Scenario.from_yaml_text, data)


@fuzz(150)
@given(text=st.text(max_size=300))
def test_fuzz_random_text(text):
    typed_or_valid(Platform.from_yaml_text, text)
    typed_or_valid(Scenario.from_yaml_text, text)


@fuzz(150)
@given(doc=st.one_of(documents, junk))
def test_fuzz_random_yaml_documents(doc):
    text = dump(doc)
    typed_or_valid(Platform.from_yaml_text, text)
    typed_or_valid(Scenario.from_yaml_text, text)
    typed_or_valid(Platform.from_dict, doc)
    typed_or_valid(Scenario.from_dict, doc)


def leaf_paths(node, prefix=()):
    """Every path into a nested dict/list, leaves and inner nodes alike."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaf_paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from leaf_paths(v, prefix + (i,))


extreme = st.one_of(
    st.sampled_from(
        [
            0,
            -1,
            1e308,
            -1e308,
            1e-308,
            5e-324,
            10**400,
            -(10**400),
            float("nan"),
            float("inf"),
            True,
            None,
            "",
            "abc",
            [],
            {},
            [1.0e308] * 3,
            [[[]]],
            {"a": {"b": {"c": 1}}},
            2**63,
            1e9,
        ]
    ),
    junk,
)


def _mutate(base: dict, data) -> dict:
    doc = copy.deepcopy(base)
    paths = [p for p in leaf_paths(doc) if p]
    path = data.draw(st.sampled_from(paths), label="path")
    value = data.draw(extreme, label="value")
    return set_path(doc, list(path), value)


PLATFORM_BASES = [yaml.safe_load((PRESETS / f"{n}.yaml").read_text()) for n in ("quad_x", "hex_tilted")]
SCENARIO_BASES = [scenario_dict()] + [
    yaml.safe_load((SCENARIOS / f"{n}.yaml").read_text()) for n in ("increasing-speed", "circle-hover", "flight")
]


@fuzz(300)
@given(st.data())
def test_fuzz_mutated_presets(data):
    base = data.draw(st.sampled_from(PLATFORM_BASES), label="preset")
    doc = _mutate(base, data)
    typed_or_valid(Platform.from_dict, doc)
    typed_or_valid(Platform.from_yaml_text, dump(doc))


@fuzz(300)
@given(st.data())
def test_fuzz_mutated_scenarios(data):
    base = data.draw(st.sampled_from(SCENARIO_BASES), label="scenario")
    doc = _mutate(base, data)
    typed_or_valid(Scenario.from_dict, doc)
    typed_or_valid(Scenario.from_yaml_text, dump(doc))


# In-range extremes: every number at an end of its range (several at once) must
# still give a valid object or a typed error, quickly (the hover computation,
# SciPy/LAPACK, sees only finite, bounded numbers).
def _edges(name: str) -> list[float]:
    from pnmpc._bounds import BOUNDS

    b = BOUNDS[name]
    lo = math.nextafter(b.lo, math.inf) if b.lo_open else float(b.lo)
    hi = math.nextafter(b.hi, -math.inf) if b.hi_open else float(b.hi)
    return [lo, hi, (lo + hi) / 2.0, math.sqrt(lo * hi) if lo > 0 else lo / 2.0 + hi / 2.0]


def _platform_number_paths(doc: dict) -> list[tuple[tuple, str]]:
    paths = [(("mass",), "mass"), (("gravity",), "gravity")]
    paths += [(("inertia", i), "inertia") for i in range(3)]
    paths += [(("propeller", k), k) for k in doc["propeller"]]
    for i, _ in enumerate(doc["rotors"]):
        paths += [(("rotors", i, "position", j), "rotor_position") for j in range(3)]
        paths += [(("rotors", i, "axis", j), "rotor_axis") for j in range(3)]
    paths += [(("sensor", "position", j), "sensor_position") for j in range(3)]
    paths += [(("sensor", "rotation_rpy_deg", j), "sensor_rotation_deg") for j in range(3)]
    paths += [(("sensor", "fov_half_angle_deg"), "fov_half_angle_deg")]
    paths += [
        (("sensor", "intrinsics", k), n)
        for k, n in (
            ("fx", "focal_length"),
            ("fy", "focal_length"),
            ("cx", "principal_point"),
            ("cy", "principal_point"),
        )
    ]
    return paths


SCENARIO_FULL = {
    **scenario_dict(),
    "seed": 1,
    "initial": {"position": [0.0, 0.0, 1.5], "velocity": [0.0, 0.0, 0.0], "attitude_deg": [0.0, 0.0, 0.0]},
    "predictor": {"process_noise": 100.0, "initial_position_std_m": 1.0, "lost_after_s": 0.25, "preview_s": 0.4},
    "plant": {
        "substep_s": 0.001,
        "mass_scale": 1.0,
        "inertia_scale": 1.0,
        "linear_drag": 0.0,
        "gust": {"start_s": 1.0, "duration_s": 0.5, "force": [1.0, 0.0, 0.0]},
        "estimate_noise": {"position": 0.0, "velocity": 0.0, "attitude": 0.0, "angular_rate": 0.0, "thrust": 0.0},
    },
}


def _scenario_number_paths(doc: dict) -> list[tuple[tuple, str]]:
    from pnmpc._bounds import BOUNDS

    out = []
    for path in leaf_paths(doc):
        if not path or not isinstance(path[-1], (int, str)):
            continue
        named = [p for p in path if isinstance(p, str)]
        if path[0] == "features":
            name = f"features.{named[-1]}" if len(named) > 1 else ""
        elif named and named[-1] == "attitude_deg":
            name = "initial.attitude_deg"
        else:
            name = ".".join(named)
        value = doc
        for p in path:
            value = value[p]
        if name in BOUNDS and isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append((path, name))
    return out


@fuzz(200)
@given(st.data())
def test_fuzz_in_range_extremes_of_platforms(data):
    base = data.draw(st.sampled_from(PLATFORM_BASES), label="preset")
    doc = copy.deepcopy(base)
    edits = data.draw(st.lists(st.sampled_from(_platform_number_paths(doc)), min_size=1, max_size=6), label="keys")
    for path, name in edits:
        set_path(doc, list(path), data.draw(st.sampled_from(_edges(name)), label=str(path)))
    typed_or_valid(Platform.from_dict, doc)


@fuzz(200)
@given(st.data())
def test_fuzz_in_range_extremes_of_scenarios(data):
    doc = copy.deepcopy(SCENARIO_FULL)
    paths = _scenario_number_paths(doc)
    assert len(paths) > 30
    edits = data.draw(st.lists(st.sampled_from(paths), min_size=1, max_size=6), label="keys")
    for path, name in edits:
        value = data.draw(st.sampled_from(_edges(name)), label=str(path))
        set_path(
            doc,
            list(path),
            int(value)
            if isinstance(base_value(doc, path), int) and name in ("seed", "controller.horizon_steps")
            else value,
        )
    typed_or_valid(Scenario.from_dict, doc)


def base_value(doc, path):
    node = doc
    for p in path:
        node = node[p]
    return node
