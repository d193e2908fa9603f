"""The campaign file's parser: every key checked, the axes expanded into runs (:mod:`pnmpc.campaign.spec`)."""

from __future__ import annotations

import copy
import itertools
import math
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._keyed_parser import name_and_description
from .._yaml_io import is_file, parse_yaml, read_text_file
from ..errors import CampaignError, PnmpcError, short_repr
from ..sim.scenario import Scenario, builtin_scenarios
from .identity import run_id_of
from .overrides import parse_scenario as _parse_scenario
from .overrides import scenario_reason as _scenario_reason
from .overrides import set_dotted
from .spec import (
    _RANDOM_KEYS,
    _TEST_FAULTS_KEY,
    _TOP_KEYS,
    MAX_AXIS_VALUES,
    MAX_RUNS,
    PERTURBATION_PREFIX,
    PERTURBATIONS,
    TEST_FAULTS_ENV,
    CampaignSpec,
    Fault,
    RunSpec,
)

__all__ = ["CampaignParser"]


class CampaignParser:
    """Checks a campaign file's mapping key by key and expands it into its runs (:func:`parse_campaign`)."""

    def __init__(self, source: str, base_dir: Path | None):
        self.source = source
        self.base_dir = base_dir

    def fail(self, key: str, message: str) -> CampaignError:
        return CampaignError(f"{self.source}: key '{key}': {message}")

    # ------------------------------------------------------------ top level
    def parse(self, data: Any) -> CampaignSpec:
        if not isinstance(data, Mapping):
            raise self.fail("name", f"the campaign file must be a mapping, got {type(data).__name__}")
        if _TEST_FAULTS_KEY in data and os.environ.get(TEST_FAULTS_ENV) != "1":
            raise self.fail(_TEST_FAULTS_KEY, f"is for the test suite only (set {TEST_FAULTS_ENV}=1 to use it)")
        unknown = sorted(str(k) for k in data if k not in _TOP_KEYS | {_TEST_FAULTS_KEY})
        if unknown:
            raise self.fail(unknown[0], f"unknown key; allowed keys: {', '.join(sorted(_TOP_KEYS))}")
        for req in ("name", "scenario"):
            if req not in data:
                raise self.fail(req, "missing required key")
        name, description = name_and_description(data, self.fail)
        base, scenario_source, scenario_base = self.base_scenario(data["scenario"])
        if "duration_s" in data:
            base["duration_s"] = data["duration_s"]
            self.check_scenario(base, scenario_source, scenario_base, "duration_s", "duration_s")
        grid = self.grid(data.get("grid", {}))
        random_keys, samples = self.random(data.get("random"), set(grid))
        seeds = self.seeds(data.get("seeds", [0]))
        logs = self.flag(data.get("logs", False), "logs")
        plots = self.flag(data.get("plots", False), "plots")
        faults = self.faults(data.get(_TEST_FAULTS_KEY, []))

        # Every value of every axis is validated alone on the base scenario first: a bad one is
        # reported with its own key, not as an error of some combination.
        for key, values in grid.items():
            for i, v in enumerate(values):
                self.check_axis(base, scenario_source, scenario_base, key, v, f"grid.{key}[{i}]")
        for key in random_keys:
            for s in samples:
                self.check_axis(base, scenario_source, scenario_base, key, s[key], f"random.ranges.{key}")

        grid_points = list(itertools.product(*grid.values())) if grid else [()]
        total = len(grid_points) * len(samples) * len(seeds)
        if total > MAX_RUNS:
            raise self.fail("grid", f"the campaign expands to {total} runs; at most {MAX_RUNS}")
        axis_keys = (*grid, *random_keys)
        runs: list[RunSpec] = []
        seen: dict[str, int] = {}
        for point in grid_points:
            for sample in samples:
                axes = dict(zip(grid, point)) | {k: sample[k] for k in random_keys}
                for seed in seeds:
                    runs.append(self.run(base, scenario_source, scenario_base, axes, seed, faults))
                    seen[runs[-1].run_id] = seen.get(runs[-1].run_id, 0) + 1
        dupes = [r for r, c in seen.items() if c > 1]
        if dupes:
            raise self.fail("grid", f"two runs resolve to the same scenario (run {dupes[0]}): an axis repeats a value")
        return CampaignSpec(
            name=name,
            description=description.strip(),
            source=self.source,
            scenario_source=scenario_source,
            axis_keys=axis_keys,
            runs=tuple(runs),
            logs=logs,
            plots=plots,
        )

    def base_scenario(self, value: Any) -> tuple[dict, str, Path | None]:
        """The scenario's raw mapping, its source and its folder."""
        if not isinstance(value, str) or not value.strip():
            raise self.fail("scenario", f"must be a built-in scenario name or a scenario file, got {short_repr(value)}")
        path = Path(value)
        if not path.is_absolute() and self.base_dir is not None:
            path = self.base_dir / path
        builtins = builtin_scenarios()
        try:
            if value in builtins and not is_file(path):
                text = (resources.files("pnmpc") / "scenarios" / f"{value}.yaml").read_text()
                source, base_dir = f"builtin:{value}", None
            elif is_file(path):
                text = read_text_file(path, CampaignError, "scenario file")
                source, base_dir = str(path), path.resolve().parent
            else:
                raise self.fail(
                    "scenario",
                    f"no such scenario file {short_repr(value)}, and not a built-in "
                    f"scenario (built-ins: {', '.join(sorted(builtins))})",
                )
            data = parse_yaml(text, source, CampaignError)
            if not isinstance(data, dict):
                raise self.fail("scenario", f"{source} is not a mapping")
            Scenario.from_dict(data, source=source, base_dir=base_dir)
        except PnmpcError as exc:
            if isinstance(exc, CampaignError) and str(exc).startswith(self.source):
                raise
            raise self.fail("scenario", str(exc)) from None
        return data, source, base_dir

    def check_scenario(self, data: dict, source: str, base_dir: Path | None, scenario_key: str, key: str) -> None:
        sentinel = "\x00campaign"
        try:
            _parse_scenario(data, sentinel, base_dir)
        except PnmpcError as exc:
            raise self.fail(key, f"in scenario {source}: {_scenario_reason(exc, sentinel)}") from None

    def resolved(self, base: dict, axes: Mapping[str, Any], seed: int | None, key_of=None) -> dict:
        data = copy.deepcopy(base)
        for key, value in axes.items():
            try:
                if key.startswith(PERTURBATION_PREFIX):
                    set_dotted(
                        data, f"plant.{PERTURBATIONS[key[len(PERTURBATION_PREFIX) :]].plant_key}", _relative(value)
                    )
                else:
                    set_dotted(data, key, value)
            except KeyError as exc:
                raise self.fail(key_of or key, str(exc.args[0])) from None
            except TypeError as exc:  # a non-number relative perturbation
                raise self.fail(key_of or key, str(exc)) from None
        if seed is not None:
            data["seed"] = seed
        return data

    def check_axis(self, base: dict, source: str, base_dir: Path | None, key: str, value: Any, where: str) -> None:
        data = self.resolved(base, {key: value}, None, where)
        self.check_scenario(data, source, base_dir, key, where)

    def run(self, base, source, base_dir, axes, seed, faults) -> RunSpec:
        data = self.resolved(base, axes, seed)
        # The combination may still be invalid (e.g. a feature out of view at the start).
        label = ", ".join(f"{k}={short_repr(v)}" for k, v in axes.items())
        sentinel = "\x00campaign"
        try:
            _parse_scenario(data, sentinel, base_dir)
        except PnmpcError as exc:
            raise self.fail(
                "grid", f"the run {label or '(base)'}, seed {seed}: {_scenario_reason(exc, sentinel)}"
            ) from None
        fault = _fault_for(faults, axes, seed)
        return RunSpec(
            run_id=run_id_of(data, base_dir, fault.value if fault else None),
            axes=dict(axes),
            seed=seed,
            scenario_data=data,
            source=source,
            base_dir=str(base_dir) if base_dir else None,
            fault=fault,
        )

    # ------------------------------------------------------------ sections
    def axis_key(self, key: Any, where: str) -> str:
        if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
            raise self.fail(
                f"{where}.{short_repr(key, 40)}",
                "an axis must be a dotted scenario key such as features.0.speed_end_mps",
            )
        if key in ("seed", "name"):
            raise self.fail(f"{where}.{key}", "seeds go in 'seeds'; the name is not an axis")
        if key == "duration_s" or key.startswith(PERTURBATION_PREFIX):
            name = key[len(PERTURBATION_PREFIX) :] if key.startswith(PERTURBATION_PREFIX) else None
            if name is not None and name not in PERTURBATIONS:
                raise self.fail(f"{where}.{key}", f"unknown perturbation; allowed: {', '.join(PERTURBATIONS)}")
        return key

    def grid(self, value: Any) -> dict[str, list]:
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail("grid", f"must be a mapping of dotted keys to lists of values, got {type(value).__name__}")
        out: dict[str, list] = {}
        for key, values in value.items():
            k = self.axis_key(key, "grid")
            if not isinstance(values, list) or not values or len(values) > MAX_AXIS_VALUES:
                raise self.fail(
                    f"grid.{k}", f"must be a list of 1 to {MAX_AXIS_VALUES} values, got {short_repr(values)}"
                )
            out[k] = values
        return out

    def random(self, value: Any, grid_keys: set[str]) -> tuple[tuple[str, ...], list[dict]]:
        if value is None:
            return (), [{}]
        if not isinstance(value, Mapping):
            raise self.fail("random", f"must be a mapping with samples, seed and ranges, got {type(value).__name__}")
        unknown = sorted(str(k) for k in value if k not in _RANDOM_KEYS)
        if unknown:
            raise self.fail(f"random.{unknown[0]}", f"unknown key; allowed keys: {', '.join(sorted(_RANDOM_KEYS))}")
        n = value.get("samples")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_AXIS_VALUES:
            raise self.fail("random.samples", f"must be an integer in [1, {MAX_AXIS_VALUES}], got {short_repr(n)}")
        seed = value.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise self.fail("random.seed", f"must be an integer >= 0, got {short_repr(seed)}")
        ranges = value.get("ranges")
        if not isinstance(ranges, Mapping) or not ranges:
            raise self.fail("random.ranges", "must be a mapping of dotted keys to [low, high]")
        keys: list[str] = []
        bounds: list[tuple[float, float]] = []
        for key, lohi in ranges.items():
            k = self.axis_key(key, "random.ranges")
            if k in grid_keys:
                raise self.fail(f"random.ranges.{k}", "is a grid axis too; give each key one place")
            ok = (
                isinstance(lohi, list)
                and len(lohi) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in lohi)
                and lohi[0] <= lohi[1]
            )
            if not ok:
                raise self.fail(
                    f"random.ranges.{k}", f"must be [low, high] with finite low <= high, got {short_repr(lohi)}"
                )
            keys.append(k)
            bounds.append((float(lohi[0]), float(lohi[1])))
        rng = np.random.default_rng(seed)
        draws = rng.uniform(0.0, 1.0, size=(n, len(keys)))
        # Rounded to 6 significant digits: the table and the run's scenario show the same number.
        samples = [
            {k: float(f"{lo + (hi - lo) * d:.6g}") for k, (lo, hi), d in zip(keys, bounds, row)} for row in draws
        ]
        return tuple(keys), samples

    def seeds(self, value: Any) -> list[int]:
        if not isinstance(value, list) or not value or len(value) > MAX_AXIS_VALUES:
            raise self.fail("seeds", f"must be a list of 1 to {MAX_AXIS_VALUES} integers >= 0, got {short_repr(value)}")
        for i, s in enumerate(value):
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < 2**63:
                raise self.fail(f"seeds[{i}]", f"must be an integer >= 0, got {short_repr(s)}")
        if len(set(value)) != len(value):
            raise self.fail("seeds", "repeats a seed")
        return list(value)

    def flag(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {short_repr(value)}")
        return value

    def faults(self, value: Any) -> list[tuple[int, dict, Fault]]:
        if not isinstance(value, list):
            raise self.fail("test_faults", f"must be a list of {{seed, fault, where}} entries, got {short_repr(value)}")
        out: list[tuple[int, dict, Fault]] = []
        for i, entry in enumerate(value):
            if not isinstance(entry, Mapping) or not {"seed", "fault"} <= set(entry) <= {"seed", "fault", "where"}:
                raise self.fail(
                    f"test_faults[{i}]", "must be {seed: N, fault: raise|diverge|exit|segfault, where: {axis: value}}"
                )
            where = entry.get("where", {})
            if not isinstance(where, Mapping):
                raise self.fail(f"test_faults[{i}].where", "must be a mapping of axis keys to values")
            try:
                out.append((int(entry["seed"]), dict(where), Fault(entry["fault"])))
            except (ValueError, TypeError):
                raise self.fail(
                    f"test_faults[{i}].fault",
                    f"must be one of {', '.join(f.value for f in Fault)}, got {short_repr(entry['fault'])}",
                ) from None
        return out


def _fault_for(faults: list[tuple[int, dict, Fault]], axes: Mapping[str, Any], seed: int) -> Fault | None:
    for s, where, fault in faults:
        if s == seed and all(k in axes and axes[k] == v for k, v in where.items()):
            return fault
    return None


def _relative(value: Any) -> float:
    """``1 + value`` for a relative perturbation."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TypeError(f"a relative perturbation must be a finite number (-0.2 is 20 % less), got {short_repr(value)}")
    return 1.0 + float(value)
