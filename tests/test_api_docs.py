"""The documentation covers the interface: every public parameter, every file key.

* Each callable of the public packages' ``__all__`` (functions, constructors,
  public methods) names each of its parameters in its numpydoc ``Parameters``
  section, and names no parameter it does not have.
* Each key the scenario parser accepts has a row in its section's table of
  docs/formats.md, and each row names a key the parser accepts; where a row
  gives its default as a value (not in words), it is the code's default, and
  its range is the code's (``pnmpc._bounds.BOUNDS``, ends and openness).
* The platform file's keys, the campaign file's keys and the campaign
  table's columns are documented likewise.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import math
import re
from pathlib import Path

import pytest

from pnmpc._bounds import section_keys

PUBLIC_PACKAGES = ("pnmpc", "pnmpc.sim", "pnmpc.perception", "pnmpc.campaign")
FORMATS = Path(__file__).resolve().parent.parent / "docs" / "formats.md"

_SECTION = re.compile(r"^(?P<indent>[ ]*)(?P<title>[A-Z][A-Za-z ]+)\n(?P=indent)-{3,}\n", re.M)
_ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*(?::.*)?$")


def numpydoc_parameters(doc: str | None) -> set[str]:
    """The names in a numpydoc docstring's ``Parameters`` and ``Other Parameters`` sections (``*``s dropped)."""
    doc = inspect.cleandoc(doc or "")
    heads = list(_SECTION.finditer(doc))
    names: set[str] = set()
    for i, head in enumerate(heads):
        if head["title"] not in ("Parameters", "Other Parameters"):
            continue
        body = doc[head.end() : heads[i + 1].start() if i + 1 < len(heads) else len(doc)]
        for line in body.splitlines():
            match = _ENTRY.match(line)  # entries start at the section's indentation, descriptions below them
            if match:
                names.update(n.strip().lstrip("*") for n in match[1].split(","))
    return names


def _public_callables():
    seen: set[int] = set()
    for package in PUBLIC_PACKAGES:
        module = importlib.import_module(package)
        for name in module.__all__:
            obj = getattr(module, name)
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            where = f"{package}.{name}"
            if inspect.isfunction(obj):
                yield where, obj, obj.__doc__
            elif inspect.isclass(obj) and not issubclass(obj, (enum.Enum, BaseException)):
                if getattr(obj, "_is_protocol", False):
                    continue  # an interface: its implementations document their methods
                if not dataclasses.is_dataclass(obj) and "__init__" in vars(obj):
                    yield where, obj.__init__, f"{obj.__doc__ or ''}\n\n{obj.__init__.__doc__ or ''}"
                for attr, value in vars(obj).items():
                    if isinstance(value, (staticmethod, classmethod)):
                        value = value.__func__
                    if not attr.startswith("_") and inspect.isfunction(value):
                        yield f"{where}.{attr}", value, value.__doc__


PUBLIC_CALLABLES = sorted(_public_callables(), key=lambda item: item[0])


def test_the_docstring_parser_reads_numpydoc():
    doc = """Summary.

    Parameters
    ----------
    t : float
        Time, s.  A line that looks: like an entry is indented, so it is not one.
    x, y : ndarray, shape (3,)
    **fields
        Shorthand.

    Returns
    -------
    out : ndarray
    """
    assert numpydoc_parameters(doc) == {"t", "x", "y", "fields"}
    assert numpydoc_parameters("Summary only.") == set()


def test_the_public_api_is_large_enough_to_check():
    # A broken walk (an import that silently yields nothing) would make the next test vacuous.
    names = {where for where, _, _ in PUBLIC_CALLABLES}
    assert len(names) > 100
    assert {"pnmpc.NMPC.step", "pnmpc.simulate", "pnmpc.campaign.run_campaign", "pnmpc.sim.Plant.step"} <= names


@pytest.mark.parametrize(("where", "function", "doc"), PUBLIC_CALLABLES, ids=[c[0] for c in PUBLIC_CALLABLES])
def test_every_public_parameter_is_documented(where, function, doc):
    parameters = [p for p in inspect.signature(function).parameters if p not in ("self", "cls")]
    documented = numpydoc_parameters(doc)
    missing = [p for p in parameters if p not in documented]
    assert not missing, f"{where}: parameters without an entry in its numpydoc 'Parameters': {missing}"
    stale = sorted(documented - set(parameters))
    assert not stale, f"{where}: documented parameters it does not have: {stale}"


# ------------------------------------------------------------------ docs/formats.md against the parser


def _formats_tables() -> dict[str, list[tuple[str, set[str]]]]:
    return _formats_tables_of(FORMATS.read_text(encoding="utf-8"))


def _formats_tables_of(text: str) -> dict[str, list[tuple[str, set[str]]]]:
    """``{section heading: [(the paragraph before the table, {backticked names of its first column})]}``."""
    tables: dict[str, list[tuple[str, set[str]]]] = {}
    heading, paragraph, current, in_paragraph = "", "", None, False
    for line in text.splitlines():
        if line.startswith("#"):
            heading, current = line.lstrip("#").strip(), None
        elif line.startswith("|"):
            if current is None:
                current = set()
                tables.setdefault(heading, []).append((paragraph, current))
                continue  # the header row
            first = line.split("|")[1]
            current.update(re.findall(r"`([^`]+)`", first))
        else:
            current = None
            if line.strip() and not in_paragraph:
                paragraph = line  # a paragraph's first line
            in_paragraph = bool(line.strip())
    return tables


def _table(section: str, introduced_by: str = "") -> set[str]:
    found = [names for intro, names in _formats_tables()[section] if intro.startswith(introduced_by)]
    assert found, f"docs/formats.md has no table in '{section}' after a line starting {introduced_by!r}"
    return found[-1] if introduced_by else found[0]


def _scenario_sections():
    from pnmpc.options import CBetaWeightLaw, CostWeights
    from pnmpc.sim import Scenario
    from pnmpc.sim._scenario_parser import _DISTURBANCE_KEYS
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    return [
        ("top level", _table("Top level"), section_keys(Scenario)),
        ("camera", _table("camera"), section_keys(CameraConfig)),
        ("controller", _table("controller"), section_keys(ControllerConfig)),
        ("controller.weights", _table("controller", "`controller.weights`"), section_keys(CostWeights)),
        ("controller.c_beta_weight", _table("controller", "`controller.c_beta_weight`"), section_keys(CBetaWeightLaw)),
        ("initial", _table("initial"), section_keys(InitialState) | {"attitude_deg"}),
        ("predictor", _table("predictor"), section_keys(PredictorConfig)),
        # gust.start_s, estimate_noise.thrust ...: their section's key is the part before the dot
        ("plant", {k.split(".")[0] for k in _table("plant")}, section_keys(PlantConfig) | _DISTURBANCE_KEYS),
    ]


@pytest.mark.parametrize(
    "index",
    range(8),
    ids=lambda i: ["top", "camera", "controller", "weights", "c_beta_weight", "initial", "predictor", "plant"][i],
)
def test_every_scenario_key_has_a_row_in_formats_md(index):
    section, documented, accepted = _scenario_sections()[index]
    assert accepted - documented == set(), f"docs/formats.md, scenario section '{section}': keys without a row"
    assert documented - accepted == set(), f"docs/formats.md, scenario section '{section}': rows the parser refuses"


def test_every_feature_motion_key_has_a_row_in_formats_md():
    from pnmpc.sim.motions import _SPEC_KEYS

    tables = [names for _, names in _formats_tables()["features"]]
    motions, keys = tables[0], tables[1]
    assert motions == {kind.value for kind in _SPEC_KEYS}
    accepted = {k for required, optional in _SPEC_KEYS.values() for k in (*required, *optional)}
    assert accepted == keys


def test_every_platform_file_key_has_a_row_in_formats_md():
    from pnmpc._platform_file import _PROPELLER_KEYS, _ROTOR_KEYS, _SENSOR_KEYS, _TOP_KEYS

    rows = _table("Platform file")
    by_prefix: dict[str, set[str]] = {"": set(), "propeller": set(), "rotors[i]": set(), "sensor": set()}
    for row in rows:
        if row.startswith("."):
            continue  # "`sensor.intrinsics.width`, `.height`": the rest of the same row's key
        prefix, _, key = row.rpartition(".")
        if prefix in by_prefix:
            by_prefix[prefix].add(key)
    assert by_prefix[""] == _TOP_KEYS
    assert by_prefix["propeller"] == _PROPELLER_KEYS
    # a rotor takes any propeller key: one row says so ("rotors[i].<propeller key>")
    assert by_prefix["rotors[i]"] == (_ROTOR_KEYS - _PROPELLER_KEYS) | {"<propeller key>"}
    assert by_prefix["sensor"] == _SENSOR_KEYS


def test_every_campaign_key_and_table_column_is_in_campaigns_md():
    from pnmpc.campaign import METRIC_COLUMNS, PERTURBATIONS
    from pnmpc.campaign.spec import _RANDOM_KEYS, _TOP_KEYS
    from pnmpc.campaign.table import RECORD_COLUMNS

    text = (FORMATS.parent / "campaigns.md").read_text(encoding="utf-8")
    example = text.split("## The campaign file", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    written = set(re.findall(r"^\s*([a-z_]+):", example, re.M))
    assert _TOP_KEYS | _RANDOM_KEYS <= written, "a campaign file key is missing from the example of docs/campaigns.md"
    columns = set().union(*(names for _, names in _formats_tables_of(text)["The table"]))
    for name in (*METRIC_COLUMNS, *RECORD_COLUMNS):
        assert name in columns, f"docs/campaigns.md, 'The table': no row names the column {name!r}"
    for name in PERTURBATIONS:
        assert f"`{name}`" in text, f"docs/campaigns.md does not describe perturbations.{name}"


def _documented_default(cell: str):
    """The value a docs/formats.md default cell starts with (a number, a bool, a backticked word, a list), or None."""
    cell = cell.strip()
    if match := re.match(r"^\[([-\d., e]+)\]", cell):
        return tuple(float(v) for v in match[1].split(","))
    if match := re.match(r"^(-?\d[\d.]*(?:e-?\d+)?)(?=$|[ :(,])", cell):
        return float(match[1])
    if match := re.match(r"^(true|false)\b", cell):
        return match[1] == "true"
    if match := re.match(r"^`([a-z_]+)`", cell):
        return match[1]
    return None  # prose ("the NMPC's ...", "level, with the reference's yaw")


def _default_rows():
    from pnmpc.options import CBetaWeightLaw
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    text = FORMATS.read_text(encoding="utf-8")
    records = {
        "camera": CameraConfig(),
        "controller": ControllerConfig(),
        "initial": InitialState(),
        "predictor": PredictorConfig(),
        "plant": PlantConfig(),
        "`controller.weights`": ControllerConfig().weights,  # a scenario's weights
        "`controller.c_beta_weight`": CBetaWeightLaw(),
    }
    heading, intro, in_paragraph = "", "", False
    for line in text.splitlines():
        if line.startswith("#"):
            heading, intro = line.lstrip("#").strip(), ""
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            names = re.findall(r"`([^`]+)`", cells[0])
            sub = intro.split(" ")[0] if intro.startswith("`controller.") else None  # a sub-table of controller
            record = records.get(sub) if sub else records.get(heading)
            if record is not None and len(names) == 1 and hasattr(record, names[0]):
                yield f"{sub or heading}: {names[0]}", getattr(record, names[0]), cells[-1]
        else:
            if line.strip() and not in_paragraph:
                intro = line
            in_paragraph = bool(line.strip())


DEFAULT_ROWS = list(_default_rows())


def test_the_default_rows_cover_the_sections():
    assert {where.split(":")[0] for where, _, _ in DEFAULT_ROWS} == {
        "camera",
        "controller",
        "initial",
        "predictor",
        "plant",
        "`controller.weights`",
        "`controller.c_beta_weight`",
    }
    assert len(DEFAULT_ROWS) > 40


@pytest.mark.parametrize(("where", "value", "cell"), DEFAULT_ROWS, ids=[w for w, _, _ in DEFAULT_ROWS])
def test_a_default_in_formats_md_is_the_code_default(where, value, cell):
    documented = _documented_default(cell)
    if documented is None:
        return  # the cell describes the default in words
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, tuple):
        value = tuple(float(v) for v in value)
    assert documented == value, f"docs/formats.md, {where}: the default {documented!r}, the code's {value!r}"


def _documented_interval(cell: str):
    """``(lo, hi, lo_open, hi_open)`` of the first interval in a range cell ("each in [0, 1e9]", "(0, 60]"), or None."""
    number = r"-?[\d.]+(?:e-?\d+)?(?: pi)?"  # "2 pi" for 2 * math.pi
    cell = cell.replace("2^63 - 1", str(2**63 - 1))
    match = re.search(rf"([\[(])\s*({number})\s*,\s*({number})\s*([\])])", cell)
    if match is None:
        return None

    def value(text: str) -> float:
        if re.fullmatch(r"-?\d+", text):
            return int(text)  # exact, as large as the seed's 2^63 - 1
        return float(text.removesuffix(" pi")) * (math.pi if text.endswith(" pi") else 1.0)

    return value(match[2]), value(match[3]), match[1] == "(", match[4] == ")"


def _ranges():
    from pnmpc._bounds import field_specs
    from pnmpc.options import CBetaWeightLaw
    from pnmpc.sim.scenario_records import CameraConfig, ControllerConfig, InitialState, PlantConfig, PredictorConfig

    classes = {
        "camera": CameraConfig,
        "controller": ControllerConfig,
        "initial": InitialState,
        "predictor": PredictorConfig,
        "plant": PlantConfig,
        "`controller.weights`": type(ControllerConfig().weights),
        "`controller.c_beta_weight`": CBetaWeightLaw,
    }
    text = FORMATS.read_text(encoding="utf-8")
    heading, intro, in_paragraph = "", "", False
    for line in text.splitlines():
        if line.startswith("#"):
            heading, intro = line.lstrip("#").strip(), ""
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            names = re.findall(r"`([^`]+)`", cells[0])
            sub = intro.split(" ")[0] if intro.startswith("`controller.") else None
            cls = classes.get(sub) if sub else classes.get(heading)
            if cls is None or len(cells) < 3:
                continue
            specs = field_specs(cls)
            for name in names:
                spec = specs.get(name)
                if spec is not None and spec.bound is not None:
                    yield f"{sub or heading}: {name}", spec.bound, cells[2]
        elif line.strip() and not in_paragraph:
            intro = line
        in_paragraph = bool(line.strip()) and not line.startswith("|")


RANGE_ROWS = list(_ranges())


def test_the_range_rows_are_many():
    assert len(RANGE_ROWS) > 30


@pytest.mark.parametrize(("where", "bound", "cell"), RANGE_ROWS, ids=[w for w, _, _ in RANGE_ROWS])
def test_a_range_in_formats_md_is_the_code_range(where, bound, cell):
    documented = _documented_interval(cell)
    assert documented is not None, f"docs/formats.md, {where}: no interval in the range {cell!r}"
    code = (bound.lo, bound.hi, bound.lo_open, bound.hi_open)
    assert documented == code, f"docs/formats.md, {where}: the range {documented}, the code's {code}"


# The platform file's rows and their BOUNDS keys (the parser names them differently).
_PLATFORM_BOUNDS = {
    "mass": "mass",
    "gravity": "gravity",
    "propeller.thrust_coefficient": "thrust_coefficient",
    "propeller.drag_coefficient": "drag_coefficient",
    "propeller.rotor_inertia": "rotor_inertia",
    "propeller.speed_min": "speed_min",
    "propeller.speed_max": "speed_max",
    "propeller.torque_min": "torque_min",
    "propeller.torque_max": "torque_max",
    "rotors[i].position": "rotor_position",
    "rotors[i].axis": "rotor_axis",
    "sensor.position": "sensor_position",
    "sensor.rotation_rpy_deg": "sensor_rotation_deg",
    "sensor.fov_half_angle_deg": "fov_half_angle_deg",
    "sensor.intrinsics.width": "image_size",
    "sensor.intrinsics.fx": "focal_length",
    "sensor.intrinsics.cx": "principal_point",
}


def _keyed_ranges():
    """``(where, Bound, range cell)`` of the rows whose keys the parsers check against ``BOUNDS`` by name."""
    from pnmpc._bounds import BOUNDS

    # section -> (prefix of the BOUNDS key, index of the range column, table index within the section)
    sections = {
        "Top level": ("", 3, 0),
        "features": ("features.", 2, 1),
        "plant": ("plant.", 2, 0),
        "initial": ("initial.", 2, 0),
        "Platform file": (None, 3, 0),
    }
    heading, table, in_table = "", -1, False
    for line in FORMATS.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            heading, table, in_table = line.lstrip("#").strip(), -1, False
            continue
        if not line.startswith("|"):
            in_table = False
            continue
        if not in_table:
            table, in_table = table + 1, True
        if heading not in sections or not line.startswith("| `"):
            continue
        prefix, column, wanted = sections[heading]
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if table != wanted or len(cells) <= column:
            continue
        for name in re.findall(r"`([^`]+)`", cells[0]):
            key = _PLATFORM_BOUNDS.get(name) if prefix is None else prefix + name
            if key in BOUNDS:
                yield f"{heading}: {name}", BOUNDS[key], cells[column]


KEYED_RANGE_ROWS = list(_keyed_ranges())


def test_the_keyed_range_rows_are_many():
    covered = {where.split(":")[0] for where, _, _ in KEYED_RANGE_ROWS}
    assert covered == {"Top level", "features", "plant", "initial", "Platform file"}
    assert len(KEYED_RANGE_ROWS) > 40


@pytest.mark.parametrize(("where", "bound", "cell"), KEYED_RANGE_ROWS, ids=[w for w, _, _ in KEYED_RANGE_ROWS])
def test_a_file_key_range_in_formats_md_is_the_code_range(where, bound, cell):
    test_a_range_in_formats_md_is_the_code_range(where, bound, cell)
