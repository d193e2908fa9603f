"""docs/formats.md and docs/campaigns.md against the parsers: one fact, checked in both places.

* Each key the scenario and platform parsers accept has a row in its
  section's table of docs/formats.md, and each row names a key they accept.
* A row's range is the code's (``pnmpc._bounds.BOUNDS``: ends, openness,
  whole numbers) and so is its unit; where a row states its default as a
  value (not in words), it is the code's default.
* The campaign file's keys and the campaign table's columns are in
  docs/campaigns.md, and the defaults its example's comments state are the parser's.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import pytest

from pnmpc._bounds import BOUNDS, Bound
from pnmpc._fields import field_specs, section_keys

DOCS = Path(__file__).resolve().parent.parent / "docs"


@dataclass(frozen=True)
class Row:
    """One row of a key table: its section heading, the table's intro line, its cells by column name."""

    heading: str
    intro: str
    cells: dict[str, str]

    @property
    def names(self) -> list[str]:
        return re.findall(r"`([^`]+)`", next(iter(self.cells.values())))

    def cell(self, *columns: str) -> str:
        return next((self.cells[c] for c in columns if c in self.cells), "")


def tables(text: str) -> list[list[Row]]:
    """Every markdown table of ``text``, its rows keyed by the header's column names."""
    out: list[list[Row]] = []
    heading, intro, previous, header = "", "", "", None
    for line in text.splitlines():
        if line.startswith("#"):
            heading, intro, header = line.lstrip("#").strip(), "", None
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if header is None:
                header = cells
                out.append([])
            elif not set(line) <= set("|-: "):
                out[-1].append(Row(heading, intro, dict(zip(header, cells))))
        else:
            header = None
            if line.strip() and not previous.strip():
                intro = line  # a paragraph's first line
        previous = line
    return out


@cache
def formats_tables() -> list[list[Row]]:
    return tables((DOCS / "formats.md").read_text(encoding="utf-8"))


def section(heading: str, intro: str = "", index: int = 0) -> list[Row]:
    """The ``index``-th table under ``heading`` (whose intro line starts with ``intro``)."""
    found = [t for t in formats_tables() if t and t[0].heading == heading and t[0].intro.startswith(intro)]
    assert len(found) > index, f"docs/formats.md: no table {index} in '{heading}' after {intro!r}"
    return found[index]


def keys_of(rows: list[Row]) -> set[str]:
    return {n for row in rows for n in row.names}


# ------------------------------------------------------------------ which keys have a row


def _scenario_sections():
    from pnmpc.options import CBetaWeightLaw, CostWeights
    from pnmpc.sim import Scenario
    from pnmpc.sim._scenario_parser import _DISTURBANCE_KEYS, _NOISE_VECTORS
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    # the parser's own sub-sections of plant (plant.gust, plant.estimate_noise)
    gust = {"gust.start_s", "gust.duration_s", "gust.force"}
    noise = {f"estimate_noise.{k}" for k in (*_NOISE_VECTORS, "thrust")}
    return {
        "top level": (keys_of(section("Top level")), section_keys(Scenario)),
        "camera": (keys_of(section("camera")), section_keys(CameraConfig)),
        "controller": (keys_of(section("controller")), section_keys(ControllerConfig)),
        "weights": (keys_of(section("controller", "`controller.weights`")), section_keys(CostWeights)),
        "c_beta_weight": (keys_of(section("controller", "`controller.c_beta_weight`")), section_keys(CBetaWeightLaw)),
        "initial": (keys_of(section("initial")), section_keys(InitialState) | {"attitude_deg"}),
        "predictor": (keys_of(section("predictor")), section_keys(PredictorConfig)),
        "plant": (keys_of(section("plant")), section_keys(PlantConfig) | _DISTURBANCE_KEYS | gust | noise),
    }


@pytest.mark.parametrize(
    "name", ["top level", "camera", "controller", "weights", "c_beta_weight", "initial", "predictor", "plant"]
)
def test_every_scenario_key_has_a_row_in_formats_md(name):
    documented, accepted = _scenario_sections()[name]
    assert accepted - documented == set(), f"docs/formats.md, scenario section '{name}': keys without a row"
    assert documented - accepted == set(), f"docs/formats.md, scenario section '{name}': rows the parser refuses"


def test_the_plant_sub_keys_are_the_parsers():
    from pnmpc.sim import Gust
    from pnmpc.sim._scenario_parser import _NOISE_VECTORS
    from pnmpc.sim.plant import EstimateNoise

    # gust.force is Gust.force_n; estimate_noise's keys are EstimateNoise's fields
    assert {f.name for f in dataclasses.fields(Gust)} == {"start_s", "duration_s", "force_n"}
    assert {f.name for f in dataclasses.fields(EstimateNoise)} == {*_NOISE_VECTORS, "thrust"}


def test_every_feature_motion_key_has_a_row_in_formats_md():
    from pnmpc.sim.motions import _SPEC_KEYS

    motions, keys = section("features", index=0), section("features", index=1)
    assert keys_of(motions) == {kind.value for kind in _SPEC_KEYS}
    assert keys_of(keys) == {k for required, optional in _SPEC_KEYS.values() for k in (*required, *optional)}


def test_every_platform_file_key_has_a_row_in_formats_md():
    from pnmpc._platform_file import _PROPELLER_KEYS, _ROTOR_KEYS, _SENSOR_KEYS, _TOP_KEYS
    from pnmpc.perception.camera import CameraIntrinsics

    by_prefix: dict[str, set[str]] = {}
    for row in section("Platform file"):
        first = row.names[0]
        for name in row.names:
            if name.startswith("."):  # "`sensor.intrinsics.width`, `.height`": the row's first key's section
                name = first.rpartition(".")[0] + name
            prefix, _, key = name.rpartition(".")
            by_prefix.setdefault(prefix, set()).add(key)
    assert by_prefix[""] == _TOP_KEYS
    assert by_prefix["propeller"] == _PROPELLER_KEYS
    # a rotor takes any propeller key: one row says so ("rotors[i].<propeller key>")
    assert by_prefix["rotors[i]"] == (_ROTOR_KEYS - _PROPELLER_KEYS) | {"<propeller key>"}
    assert by_prefix["sensor"] == _SENSOR_KEYS
    assert by_prefix["sensor.intrinsics"] == {f.name for f in dataclasses.fields(CameraIntrinsics)}
    assert set(by_prefix) == {"", "propeller", "rotors[i]", "sensor", "sensor.intrinsics"}


def test_each_motion_and_reference_row_lists_its_own_keys():
    from pnmpc.sim._scenario_parser import _REFERENCE_KEYS
    from pnmpc.sim.motions import _SPEC_KEYS

    def required_and_optional(cell: str) -> tuple[set[str], set[str]]:
        optional = set(re.findall(r"\*`([^`]+)`\*", cell))
        return set(re.findall(r"`([^`]+)`", cell)) - optional, optional

    keys_column = "keys (required; *optional*)"
    for row in section("features", index=0):
        required, optional = _SPEC_KEYS[next(k for k in _SPEC_KEYS if k.value == row.names[0])]
        assert required_and_optional(row.cells[keys_column]) == (set(required), set(optional)), row.names[0]
    rows = {row.names[0]: row for row in section("reference")}
    assert set(rows) == {kind.value for kind in _REFERENCE_KEYS}
    for kind, (record, required) in _REFERENCE_KEYS.items():
        documented_required, documented_optional = required_and_optional(rows[kind.value].cells[keys_column])
        assert documented_required == required, kind.value
        assert documented_optional == (section_keys(record) - required) | {"yaw_deg"}, kind.value
        defaults = dict(re.findall(r"\*`(\w+)`\* \(default (-?[\d.]+)\)", rows[kind.value].cells[keys_column]))
        for name, value in defaults.items():
            field = next(f for f in dataclasses.fields(record) if f.name == name)
            assert float(value) == field.default, f"reference {kind.value}: {name}'s default"


def test_each_choice_row_lists_the_enums_values():
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, PlantConfig, PredictorConfig

    checked = 0
    for heading, record in (
        ("camera", CameraConfig),
        ("controller", ControllerConfig),
        ("predictor", PredictorConfig),
        ("plant", PlantConfig),
    ):
        specs = field_specs(record)
        for row in section(heading):
            for name in row.names:
                spec = specs.get(name)
                if spec is None or spec.choices is None:
                    continue
                values = set(re.findall(r"`([^`]+)`", row.cell("range / values", "range")))
                assert values == {m.value for m in spec.choices}, f"docs/formats.md, {heading}: {name}'s values"
                checked += 1
    assert checked >= 8


# ------------------------------------------------------------------ ranges, units, defaults


def _interval(cell: str):
    """``(lo, hi, lo_open, hi_open)`` of the first interval in a range cell ("each in [0, 1e9]"), or None."""
    number = r"-?[\d.]+(?:e-?\d+)?(?: pi)?"  # "2 pi" for 2 * math.pi
    cell = cell.replace("2^63 - 1", str(2**63 - 1))
    match = re.search(rf"([\[(])\s*({number})\s*,\s*({number})\s*([\])])", cell)
    if match is None and (dashed := re.match(r"^(\d+)–(\d+) ", cell)):  # "4–64 entries"
        return int(dashed[1]), int(dashed[2]), False, False
    if match is None:
        return None

    def value(text: str) -> float:
        if re.fullmatch(r"-?\d+", text):
            return int(text)  # exact, as large as the seed's 2^63 - 1
        return float(text.removesuffix(" pi")) * (math.pi if text.endswith(" pi") else 1.0)

    return value(match[2]), value(match[3]), match[1] == "(", match[4] == ")"


_SUPERSCRIPTS = str.maketrans({"²": "^2", "³": "^3", "⁴": "^4", "⁵": "^5", "–": ""})


def _unit(cell: str) -> str:
    return cell.translate(_SUPERSCRIPTS).strip()


# The platform file's rows and their BOUNDS keys (the parser names them differently).
_PLATFORM_BOUNDS = {
    "mass": "mass",
    "inertia": "inertia",
    "gravity": "gravity",
    "propeller.thrust_coefficient": "thrust_coefficient",
    "propeller.drag_coefficient": "drag_coefficient",
    "propeller.rotor_inertia": "rotor_inertia",
    "propeller.speed_min": "speed_min",
    "propeller.speed_max": "speed_max",
    "propeller.torque_min": "torque_min",
    "propeller.torque_max": "torque_max",
    "rotors": "rotor_count",
    "rotors[i].position": "rotor_position",
    "rotors[i].axis": "rotor_axis",
    "sensor.position": "sensor_position",
    "sensor.rotation_rpy_deg": "sensor_rotation_deg",
    "sensor.fov_half_angle_deg": "fov_half_angle_deg",
    "sensor.intrinsics.width": "image_size",
    "sensor.intrinsics.fx": "focal_length",
    "sensor.intrinsics.cx": "principal_point",
}
# Rows with a range that BOUNDS does not hold (checked elsewhere), or none.
_NO_BOUND = {
    "Top level": {
        "name",
        "description",
        "platform",
        "camera",
        "features",
        "reference",
        "controller",
        "initial",
        "predictor",
        "plant",
    },
    "Platform file": {
        "name",
        "propeller",
        "sensor",
        "sensor.intrinsics",
        "rotors[i].spin",
        "rotors[i].<propeller key>",
    },
    "plant": {"rotor_inertia_effects", "gust", "estimate_noise", "engine"},
}


def _record_bounds():
    """Rows of the record-backed sections: ``(where, row, Bound)``, the bound from the record's field spec."""
    from pnmpc.options import CBetaWeightLaw, CostWeights
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    for rows, record in (
        (section("camera"), CameraConfig),
        (section("controller"), ControllerConfig),
        (section("controller", "`controller.weights`"), CostWeights),
        (section("controller", "`controller.c_beta_weight`"), CBetaWeightLaw),
        (section("initial"), InitialState),
        (section("predictor"), PredictorConfig),
        (section("plant"), PlantConfig),
    ):
        specs = field_specs(record)
        for row in rows:
            for name in row.names:
                spec = specs.get(name)
                if spec is not None and spec.bound is not None:
                    yield (
                        f"{row.intro.split(' ')[0] if row.intro.startswith('`') else row.heading}: {name}",
                        row,
                        spec.bound,
                    )


def _keyed_bounds():
    """Rows whose keys the parsers check against ``BOUNDS`` by name: ``(where, row, Bound)``."""
    for heading, prefix, index in (
        ("Top level", "", 0),
        ("features", "features.", 1),
        ("plant", "plant.", 0),
        ("initial", "initial.", 0),
        ("Platform file", None, 0),
    ):
        for row in section(heading, index=index):
            for name in row.names:
                if name.startswith(".") or name in _NO_BOUND.get(heading, ()):
                    continue
                key = _PLATFORM_BOUNDS.get(name) if prefix is None else prefix + name
                assert key in BOUNDS, f"docs/formats.md, {heading}: the row {name!r} names no key the parser checks"
                yield f"{heading}: {name}", row, BOUNDS[key]


BOUND_ROWS = [*_record_bounds(), *_keyed_bounds()]


def test_the_bound_rows_cover_the_tables():
    assert {where.split(":")[0] for where, _, _ in BOUND_ROWS} == {
        "camera",
        "controller",
        "`controller.weights`",
        "`controller.c_beta_weight`",
        "initial",
        "predictor",
        "plant",
        "Top level",
        "features",
        "Platform file",
    }
    assert len(BOUND_ROWS) > 80


def test_every_bound_of_a_file_key_is_documented():
    documented = {bound for _, _, bound in BOUND_ROWS}
    prefixes = ("plant.", "features.", "initial.", "camera.", "predictor.", "weights.", "c_beta_weight.")
    platform = set(_PLATFORM_BOUNDS.values())
    expected = {k for k in BOUNDS if k.startswith(prefixes) or k in platform}
    missing = sorted(k for k in expected if BOUNDS[k] not in documented)
    assert not missing, f"docs/formats.md: no row gives the range of {missing}"


@pytest.mark.parametrize(("where", "row", "bound"), BOUND_ROWS, ids=[w for w, _, _ in BOUND_ROWS])
def test_a_range_and_unit_in_formats_md_are_the_codes(where, row, bound: Bound):
    cell = row.cell("range", "range / values")
    documented = _interval(cell)
    assert documented is not None, f"docs/formats.md, {where}: no interval in the range {cell!r}"
    assert documented == (bound.lo, bound.hi, bound.lo_open, bound.hi_open), f"docs/formats.md, {where}: range"
    if bound.integer:
        assert "integer" in cell or "entries" in cell, (
            f"docs/formats.md, {where}: the code takes whole numbers only, the row does not say so"
        )
    if not bound.unit.startswith("("):  # "(weight)", "(factor)": words, not a unit
        unit = _unit(row.cell("unit"))
        assert unit == bound.unit, f"docs/formats.md, {where}: the unit {unit!r}, the code's {bound.unit!r}"


def _documented_default(cell: str):
    """The value a default cell starts with (a number, a bool, a backticked word, a list), or None."""
    cell = cell.strip()
    if match := re.match(r"^\[([-\d., e]+)\]", cell):
        return tuple(float(v) for v in match[1].split(","))
    if match := re.match(r"^(-?\d[\d.]*(?:e-?\d+)?)(?=$|[ :;(,])", cell):
        return float(match[1])
    if match := re.match(r"^(true|false)\b", cell):
        return match[1] == "true"
    if match := re.match(r"^`([a-z_]+)`", cell):
        return match[1]
    return None  # prose ("level, with the reference's yaw")


def _default_rows():
    """``(where, code default, documented value)`` of every row that states its default as a value."""
    from pnmpc import NMPCOptions
    from pnmpc.options import CBetaWeightLaw
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    nmpc = NMPCOptions()
    for rows, record in (
        (section("camera"), CameraConfig()),
        (section("controller"), ControllerConfig()),
        (section("controller", "`controller.weights`"), ControllerConfig().weights),  # a scenario's
        (section("controller", "`controller.c_beta_weight`"), CBetaWeightLaw()),
        (section("initial"), InitialState()),
        (section("predictor"), PredictorConfig()),
        (section("plant"), PlantConfig()),
    ):
        for row in rows:
            cell = row.cell("default", "default / notes")
            names = [n for n in row.names if hasattr(record, n)]
            # "5000, 100" for `slack_l1`, `slack_l2`: one value per key
            values = [v.strip() for v in re.split(r",\s*(?![^\[]*\])", cell.split(" (")[0])][: len(names)]
            for name, value in zip(names, values if len(names) > 1 else [cell]):
                code = getattr(record, name)
                if code is None and (match := re.match(r"^the NMPC's \((`?[^)`]+`?)\)", value)):
                    # "the NMPC's (100)": the NMPCOptions default of the same name
                    code, value = getattr(nmpc, name), match[1]
                documented = _documented_default(value)
                if documented is not None:
                    yield (
                        f"{row.intro.split(' ')[0] if row.intro.startswith('`') else row.heading}: {name}",
                        code,
                        documented,
                    )


DEFAULT_ROWS = list(_default_rows())


def test_the_default_rows_are_many():
    names = {where for where, _, _ in DEFAULT_ROWS}
    assert {
        "controller: slack_l1",
        "controller: slack_l2",
        "controller: qp_mu0",
        "controller: qp_tol",
        "controller: qp_solver",
    } <= names
    assert len(DEFAULT_ROWS) > 35


@pytest.mark.parametrize(("where", "code", "documented"), DEFAULT_ROWS, ids=[w for w, _, _ in DEFAULT_ROWS])
def test_a_default_in_formats_md_is_the_codes(where, code, documented):
    if isinstance(code, enum.Enum):
        code = code.value
    if isinstance(code, tuple):
        code = tuple(float(v) for v in code)
    assert documented == code, f"docs/formats.md, {where}: the default {documented!r}, the code's {code!r}"


def test_the_top_level_and_platform_defaults_are_the_codes():
    from pnmpc.platform import DEFAULT_GRAVITY
    from pnmpc.sim.scenario import Scenario

    top = {n: row for row in section("Top level") for n in row.names}
    text = (resources.files("pnmpc") / "scenarios" / "increasing-speed.yaml").read_text()
    assert "seed:" not in text
    unseeded = Scenario.from_yaml_text(text)
    assert _documented_default(top["seed"].cell("default / notes")) == unseeded.seed
    platform = {n: row for row in section("Platform file") for n in row.names}
    assert _documented_default(platform["gravity"].cell("default / notes")) == DEFAULT_GRAVITY


def test_the_motions_optional_defaults_are_the_codes():
    from pnmpc.sim.motions import motion_from_spec

    rows = {row.names[0]: row for row in section("features", index=0)}
    defaults = {
        kind: dict(re.findall(r"\*`(\w+)`\* \(default (-?[\d.]+)", row.cell("keys (required; *optional*)")))
        for kind, row in rows.items()
    }
    assert defaults["back_and_forth"].keys() == {"ramp_time_s"} and defaults["circle"].keys() == {"phase_deg"}
    back = motion_from_spec(
        {"motion": "back_and_forth", "start": [0, 0, 0], "end": [1, 0, 0], "speed_start_mps": 1, "speed_end_mps": 2},
        "test",
    )
    assert back.ramp_time_s == float(defaults["back_and_forth"]["ramp_time_s"])
    circle = motion_from_spec({"motion": "circle", "center": [0, 0, 0], "radius": 1, "speed_mps": 1}, "test")
    assert circle.phase0 == math.radians(float(defaults["circle"]["phase_deg"]))


def test_the_plant_mismatch_and_noise_defaults_are_the_codes():
    from pnmpc.sim.plant import PlantDisturbances

    nominal = PlantDisturbances()
    compared = 0
    for row in section("plant"):
        cell = row.cell("default")
        for name in row.names:
            first, _, rest = name.partition(".")
            holder = nominal.estimate_noise if first == "estimate_noise" else nominal
            field = rest if first == "estimate_noise" else first
            if not hasattr(holder, field) or field in ("gust", "estimate_noise"):
                continue
            documented, code = _documented_default(cell), getattr(holder, field)
            if documented is None:
                continue
            # "1" for a vector means the number three times (scalar_ok keys)
            values = set(code) if isinstance(code, tuple) else {code}
            assert values == {documented}, (
                f"docs/formats.md, plant: {name}'s default {documented!r}, the code's {code!r}"
            )
            compared += 1
    assert compared >= 12


@pytest.mark.parametrize("file", ["scenario", "platform"])
def test_the_name_and_description_limits_are_the_documented_ones(file):
    from pnmpc import Platform
    from pnmpc.errors import PlatformError, ScenarioError
    from pnmpc.sim.scenario import Scenario

    heading = "Top level" if file == "scenario" else "Platform file"
    rows = {n: row for row in section(heading) for n in row.names}
    limits = re.match(r"^(\d+)–(\d+) of `A-Za-z0-9_-`", rows["name"].cell("range"))
    low, high = int(limits[1]), int(limits[2])
    name = "scenarios/increasing-speed.yaml" if file == "scenario" else "presets/quad_x.yaml"
    text = (resources.files("pnmpc") / name).read_text()
    current = re.search(r"^name: (\S+)", text, re.M)[1]

    def load(**changes):
        changed = text.replace(f"name: {current}", f"name: {changes.get('name', current)}", 1)
        if "description" in changes:
            changed = re.sub(r"^description: .*$", f'description: "{changes["description"]}"', changed, flags=re.M)
        return Scenario.from_yaml_text(changed) if file == "scenario" else Platform.from_yaml_text(changed)

    error = ScenarioError if file == "scenario" else PlatformError
    assert low == 1
    load(name="n" * high)
    with pytest.raises(error, match="key 'name'"):
        load(name="n" * (high + 1))
    if file == "scenario":
        limit = int(re.search(r"at most (\d+) characters", rows["description"].cell("range"))[1])
        load(description="d" * limit)
        with pytest.raises(error, match="key 'description'"):
            load(description="d" * (limit + 1))


# ------------------------------------------------------------------ docs/campaigns.md


def test_every_campaign_key_and_table_column_is_in_campaigns_md():
    from pnmpc.campaign import METRIC_COLUMNS, PERTURBATIONS
    from pnmpc.campaign.spec import _RANDOM_KEYS, _TOP_KEYS
    from pnmpc.campaign.table import RECORD_COLUMNS

    text = (DOCS / "campaigns.md").read_text(encoding="utf-8")
    example = text.split("## The campaign file", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    assert set(re.findall(r"^([a-z_]+):", example, re.M)) == _TOP_KEYS
    random_block = example.split("\nrandom:", 1)[1].split("\nseeds:", 1)[0]
    assert set(re.findall(r"^  ([a-z_]+):", random_block, re.M)) == _RANDOM_KEYS
    columns = keys_of([row for table in tables(text) if table and table[0].heading == "The table" for row in table])
    for name in (*METRIC_COLUMNS, *RECORD_COLUMNS):
        assert name in columns, f"docs/campaigns.md, 'The table': no row names the column {name!r}"
    for name, perturbation in PERTURBATIONS.items():
        mapping = f"`{name}` →\n?\\s*`plant\\.{perturbation.plant_key}"
        assert re.search(mapping, text), f"docs/campaigns.md does not map perturbations.{name} to its plant key"


def _documented_file_keys() -> set[str]:
    """Every key docs/formats.md has a row for, by its full dotted name (``controller.weights.position``)."""
    keys = {n for n in keys_of(section("Top level"))} | {n for n in keys_of(section("Platform file"))}
    for heading in ("camera", "controller", "initial", "predictor", "plant"):
        keys |= {f"{heading}.{n}" for n in keys_of(section(heading))}
    for sub in ("controller.weights", "controller.c_beta_weight"):
        keys |= {f"{sub}.{n}" for n in keys_of(section("controller", f"`{sub}`"))}
    return keys


def test_every_file_key_a_docstring_names_has_a_row():
    import importlib
    import inspect

    documented = _documented_file_keys()
    named = 0
    for module_name in ("pnmpc.platform", "pnmpc.platform_parts", "pnmpc.weights", "pnmpc.options", "pnmpc.sim"):
        module = importlib.import_module(module_name)
        for obj in vars(module).values():
            if inspect.isclass(obj) and obj.__module__.startswith("pnmpc"):
                for key in re.findall(r"file key `+([^`]+)`+", inspect.getdoc(obj) or ""):
                    assert key in documented, f"{obj.__name__}'s docstring names the file key {key!r}, no row has it"
                    named += 1
    assert named > 40


def test_the_campaign_examples_stated_defaults_are_the_parsers():
    """Each "(default V)" in the example's comments, and the optional duration, against a file that leaves the key out."""
    from pnmpc.campaign import parse_campaign
    from pnmpc.sim import Scenario

    text = (DOCS / "campaigns.md").read_text(encoding="utf-8")
    example = text.split("## The campaign file", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    stated = dict(re.findall(r"^([a-z_]+):.*#.*\(default ([^)]+)\)", example, re.M))
    assert stated == {"seeds": "[0]", "logs": "false", "plots": "false"}, stated
    spec = parse_campaign("name: d\nscenario: flight\ngrid: {camera.latency_s: [0.0, 0.01]}\n", source="d.yaml")
    read = {
        "seeds": str(sorted({run.seed for run in spec.runs})),
        "logs": str(spec.logs).lower(),
        "plots": str(spec.plots).lower(),
    }
    assert read == stated
    assert "duration_s: 10.0" in example and "optional: overrides the scenario's" in example
    assert spec.runs[0].scenario().duration_s == Scenario.load("flight").duration_s


def test_the_initial_tilt_limit_is_stated_as_the_code_refuses_it():
    """initial.attitude's second rule, "roll and pitch within (-80, 80) deg", in the row, the docstring and the code."""
    import math

    from pnmpc.errors import ScenarioError
    from pnmpc.sim import InitialState
    from pnmpc.sim.scenario_records import MAX_INITIAL_TILT_RAD

    limit = math.degrees(MAX_INITIAL_TILT_RAD)
    rule = f"within (-{limit:g}, {limit:g}) deg"
    row = next(row for row in section("initial") if "attitude" in row.names)
    assert rule in row.cell("range"), f"docs/formats.md, initial.attitude: {row.cell('range')!r} lacks {rule!r}"
    assert rule in " ".join(InitialState.__doc__.split())
    inside = math.radians(limit) * (1 - 1e-9)
    InitialState(attitude=(inside, -inside, 0.0))
    with pytest.raises(ScenarioError, match=re.escape(rule)):
        InitialState(attitude=(0.0, -MAX_INITIAL_TILT_RAD, 0.0))
