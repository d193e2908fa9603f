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

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .._yaml_io import is_file, parse_yaml, read_text_file
from ..errors import CampaignError, short_repr
from ..sim.scenario import Scenario
from .overrides import parse_scenario as _parse_scenario

__all__ = [
    "PERTURBATIONS",
    "TEST_FAULTS_ENV",
    "CampaignSpec",
    "Fault",
    "RunSpec",
    "builtin_campaigns",
    "load_campaign",
]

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
    from ._parser import CampaignParser  # it builds this module's records

    data = parse_yaml(text, source, CampaignError)
    return CampaignParser(source, base_dir).parse(data)
