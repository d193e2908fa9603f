"""Campaign files: a base scenario, its axes, plant perturbations and seeds.

A campaign file (``docs/formats.md``, "Campaign file"; ``docs/campaigns.md``) is
YAML, read with the safe loader and checked key by key; every error is one
line naming the campaign file and the key (:class:`pnmpc.errors.CampaignError`)::

    name: speed-sweep                   # letters, digits, '_' and '-'
    description: one line               # optional
    scenario: increasing-speed          # a built-in name, or a scenario file (relative to this file)
    duration_s: 10.0                    # optional: overrides the scenario's
    grid:                               # every combination of these dotted scenario keys
      features.0.speed_end_mps: [1.0, 2.0]
      controller.perception: [true, false]
      perturbations.mass: [-0.2, 0.0, 0.2]   # plant only, relative (see below)
    random:                             # optional: seeded uniform samples, crossed with the grid
      samples: 6
      seed: 0
      ranges:
        camera.latency_s: [0.0, 0.03]
        perturbations.inertia: [-0.2, 0.2]
    seeds: [0, 1]                       # each point runs once per seed (default [0])
    logs: false                         # write each run's log.csv (default false)
    plots: false                        # draw each run's PNG pages (default false)

An axis key is a dotted path into the scenario file's mapping (a list entry
by its 0-based index: ``features.0.speed_end_mps``).  Each run's scenario is
the base scenario's YAML mapping with the run's values written at those paths,
parsed by :meth:`pnmpc.sim.Scenario.from_dict`: an override is validated
exactly like the same value written in a scenario file.

``perturbations.<name>`` are relative changes of the *plant's* platform only
(the controller keeps the nominal model): ``value`` = -0.2 is 20 % less.  They
map onto the scenario's plant mismatch keys (:data:`PERTURBATIONS`).

**Test only:** a ``test_faults`` key makes chosen runs fail on purpose, so
that the test suite can check the campaign's fault handling.  It is not part
of the campaign file format: it is refused unless the environment variable
``PNMPC_CAMPAIGN_TEST_FAULTS`` is ``1`` (:data:`TEST_FAULTS_ENV`; the tests
set it)::

    test_faults:
      - {seed: 1, fault: raise, where: {features.0.speed_end_mps: 2.0}}   # raise | diverge | exit | segfault

The runs of that seed (and, with ``where``, those axis values) fail:
``raise`` raises in the run, ``diverge`` raises the loop's divergence error,
``exit`` ends the worker process with ``os._exit(3)``, ``segfault`` sends it
SIGSEGV.  The fault is part of the run's identity.
"""

from __future__ import annotations

import copy
import enum
import itertools
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._yaml_io import is_file, parse_yaml, read_text_file
from ..errors import CampaignError, PnmpcError, short_repr
from ..sim.scenario import Scenario, builtin_scenarios
from .identity import run_id_of
from .overrides import parse_scenario as _parse_scenario
from .overrides import scenario_reason as _scenario_reason
from .overrides import set_dotted

__all__ = [
    "PERTURBATIONS",
    "TEST_FAULTS_ENV",
    "CampaignSpec",
    "Fault",
    "RunSpec",
    "builtin_campaigns",
    "load_campaign",
]

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_TOP_KEYS = {"name", "description", "scenario", "duration_s", "grid", "random", "seeds", "logs", "plots"}
#: The test-only key, accepted only when :data:`TEST_FAULTS_ENV` is ``1``.
_TEST_FAULTS_KEY = "test_faults"
#: The environment variable that lets a campaign file hold ``test_faults`` (the test suite sets it to ``1``).
TEST_FAULTS_ENV = "PNMPC_CAMPAIGN_TEST_FAULTS"
_RANDOM_KEYS = {"samples", "seed", "ranges"}
#: Most runs one campaign may expand to.
MAX_RUNS = 100_000
#: Most values of one grid axis, and most random samples.
MAX_AXIS_VALUES = 10_000
PERTURBATION_PREFIX = "perturbations."


@dataclass(frozen=True)
class _Perturbation:
    """How a relative plant perturbation maps onto the scenario's ``plant:`` keys."""

    plant_key: str
    what: str


#: Plant-only perturbations: ``perturbations.<name>: r`` sets ``plant.<plant_key>: 1 + r``.
PERTURBATIONS: Mapping[str, _Perturbation] = {
    "mass": _Perturbation("mass_scale", "mass"),
    "inertia": _Perturbation("inertia_scale", "every diagonal entry of the inertia"),
    "thrust_coefficient": _Perturbation("thrust_coefficient_scale", "every rotor's c_f"),
    "drag_coefficient": _Perturbation("drag_coefficient_scale", "every rotor's c_tau"),
    "rotor_inertia": _Perturbation("rotor_inertia_scale", "every rotor's J_r"),
}


class Fault(enum.Enum):
    """Faults a run can be made to have on purpose (``test_faults``, tests only)."""

    RAISE = "raise"
    DIVERGE = "diverge"
    EXIT = "exit"
    SEGFAULT = "segfault"


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    Attributes
    ----------
    run_id : str
        Hash of the resolved scenario (and the fault), 16 hex digits: the run's folder name.
    axes : dict of str -> value
        The run's value of every axis key (grid and random), as in the file.
    seed : int
    scenario_data : dict
        The resolved scenario mapping (what :meth:`Scenario.from_dict` parses).
    source : str
        Where the base scenario came from (for messages).
    base_dir : str or None
        Where the scenario's relative platform path resolves.
    fault : Fault or None
    """

    run_id: str
    axes: dict[str, Any]
    seed: int
    scenario_data: dict[str, Any]
    source: str
    base_dir: str | None
    fault: Fault | None = None

    def scenario(self) -> Scenario:
        """The run's validated :class:`Scenario`."""
        base_dir = Path(self.base_dir) if self.base_dir else None
        return _parse_scenario(self.scenario_data, f"{self.source} (run {self.run_id})", base_dir)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file.  Build it with :func:`load_campaign`.

    Attributes
    ----------
    name, description, source : str
    scenario_source : str
    axis_keys : tuple of str
        Grid keys then random keys, in file order: the table's axis columns.
    runs : tuple of RunSpec
    logs, plots : bool
    """

    name: str
    description: str
    source: str
    scenario_source: str
    axis_keys: tuple[str, ...]
    runs: tuple[RunSpec, ...] = field(repr=False)
    logs: bool = False
    plots: bool = False

    @property
    def has_perception_axis(self) -> bool:
        return "controller.perception" in self.axis_keys


def builtin_campaigns() -> dict[str, str]:
    """Built-in campaign names and their one-line descriptions."""
    out: dict[str, str] = {}
    for entry in sorted((resources.files("pnmpc") / "campaigns").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            try:
                data = parse_yaml(entry.read_text(), entry.name, CampaignError)
            except CampaignError:
                data = {}
            desc = data.get("description", "") if isinstance(data, Mapping) else ""
            out[entry.name[: -len(".yaml")]] = str(desc).strip()
    return out


def load_campaign(name_or_path: str | Path) -> CampaignSpec:
    """Load a built-in campaign by name, or a campaign file, and expand its runs.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in campaign's name (an existing file of that name wins), or a campaign file; its
        relative scenario path resolves against the file's folder.

    Raises
    ------
    CampaignError
        One line naming the file and the key.
    """
    text = str(name_or_path)
    builtins = builtin_campaigns()
    if text in builtins and not is_file(text):
        content = (resources.files("pnmpc") / "campaigns" / f"{text}.yaml").read_text()
        return parse_campaign(content, source=f"builtin:{text}", base_dir=None)
    path = Path(text)
    if not is_file(path):
        raise CampaignError(
            f"{short_repr(text, 200)}: no such campaign file, and not a built-in campaign "
            f"(built-ins: {', '.join(sorted(builtins))})"
        )
    content = read_text_file(path, CampaignError, "campaign file")
    return parse_campaign(content, source=str(path), base_dir=path.resolve().parent)


def parse_campaign(text: str, source: str = "<string>", base_dir: Path | None = None) -> CampaignSpec:
    """Parse campaign YAML text; see the module docstring for the keys.

    Parameters
    ----------
    text : str or bytes
        The campaign file's YAML (UTF-8 if bytes).
    source : str, optional
        Where the text came from, named in the errors.
    base_dir : Path, optional
        Where a relative scenario file path resolves; the current directory if None.

    Raises
    ------
    CampaignError
        One line naming ``source`` (and the key, for a refused value).
    """
    data = parse_yaml(text, source, CampaignError)
    return _CampaignParser(source, base_dir).parse(data)


# --------------------------------------------------------------------------- parser


class _CampaignParser:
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
        name = data["name"]
        if not isinstance(name, str) or not _NAME_RE.match(name) or len(name) > 64:
            raise self.fail("name", f"must be 1 to 64 letters, digits, '_' and '-' only, got {short_repr(name)}")
        description = data.get("description", "")
        if not isinstance(description, str) or len(description) > 500:
            raise self.fail("description", "must be a string of at most 500 characters")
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
