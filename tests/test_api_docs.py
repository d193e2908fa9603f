"""The docstrings cover the public API (the files' keys: tests/test_formats_doc.py).

* Each callable of the public packages' ``__all__`` (functions, constructors,
  public methods) names each of its parameters in its numpydoc ``Parameters``
  section (a class's or its ``__init__``'s), and names no parameter it does not have.
* Each field of a public record (a dataclass) has an entry in its class
  docstring's ``Attributes`` or ``Parameters`` section, and no entry names a
  field it does not have.
* A range an entry states ("in (0, 1e9]") is the field's bound in ``pnmpc._bounds``
  (and NMPC's ``n_features``, ``horizon_steps``, ``horizon_s``: the scenario keys').
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import re

import pytest

PUBLIC_PACKAGES = ("pnmpc", "pnmpc.options", "pnmpc.weights", "pnmpc.sim", "pnmpc.perception", "pnmpc.campaign")

_SECTION = re.compile(r"^(?P<indent>[ ]*)(?P<title>[A-Z][A-Za-z ]+)\n(?P=indent)-{3,}\n", re.M)
_ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*(?::.*)?$")


def numpydoc_entries(doc: str | None, sections: tuple[str, ...] = ("Parameters", "Other Parameters")) -> dict[str, str]:
    """``{name: its entry's text}`` of a numpydoc docstring's ``sections`` (``*``s dropped)."""
    doc = inspect.cleandoc(doc or "")
    heads = list(_SECTION.finditer(doc))
    entries: dict[str, str] = {}
    for i, head in enumerate(heads):
        if head["title"] not in sections:
            continue
        body = doc[head.end() : heads[i + 1].start() if i + 1 < len(heads) else len(doc)]
        names: list[str] = []
        for line in body.splitlines():
            match = _ENTRY.match(line)  # entries start at the section's indentation, descriptions below them
            if match:
                names = [n.strip().lstrip("*") for n in match[1].split(",")]
                entries.update(dict.fromkeys(names, line))
            else:
                for name in names:
                    entries[name] += " " + line.strip()
    return entries


def numpydoc_parameters(doc: str | None, sections: tuple[str, ...] = ("Parameters", "Other Parameters")) -> set[str]:
    """The names in a numpydoc docstring's ``sections``."""
    return set(numpydoc_entries(doc, sections))


def _public_objects():
    """``(where, object)`` of each name in the public packages' ``__all__``, each object once."""
    seen: set[int] = set()
    for package in PUBLIC_PACKAGES:
        module = importlib.import_module(package)
        for name in module.__all__:
            obj = getattr(module, name)
            if id(obj) not in seen:
                seen.add(id(obj))
                yield f"{package}.{name}", obj


def _public_callables():
    for where, obj in _public_objects():
        if inspect.isfunction(obj):
            yield where, obj, obj.__doc__
        elif inspect.isclass(obj) and not issubclass(obj, (enum.Enum, BaseException)):
            if getattr(obj, "_is_protocol", False):
                continue  # an interface: its implementations document their methods
            if not dataclasses.is_dataclass(obj) and "__init__" in vars(obj):
                yield where, obj.__init__, (obj.__doc__, obj.__init__.__doc__)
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
    # numpydoc allows a constructor's parameters in the class docstring or in __init__'s
    docs = doc if isinstance(doc, tuple) else (doc,)
    documented = set().union(*(numpydoc_parameters(d) for d in docs))
    missing = [p for p in parameters if p not in documented]
    assert not missing, f"{where}: parameters without an entry in its numpydoc 'Parameters': {missing}"
    stale = sorted(documented - set(parameters))
    assert not stale, f"{where}: documented parameters it does not have: {stale}"
    # a number the entry calls its default is the signature's
    entries: dict[str, str] = {}
    for d in docs:
        entries.update(numpydoc_entries(d))
    for name, parameter in inspect.signature(function).parameters.items():
        stated = re.search(r"\(default (-?\d[\d.]*(?:e-?\d+)?)[),; ]", entries.get(name, ""))
        value = parameter.default
        if stated and isinstance(value, (int, float)) and not isinstance(value, bool):
            assert float(stated[1]) == value, f"{where}: {name}'s entry says default {stated[1]}, the code's {value}"


PUBLIC_RECORDS = sorted(
    ((where, obj) for where, obj in _public_objects() if inspect.isclass(obj) and dataclasses.is_dataclass(obj)),
    key=lambda item: item[0],
)


def test_the_parser_reads_a_constructor_documented_in_init():
    class Documented:
        """Summary."""

        def __init__(self, a):
            """Make one.

            Parameters
            ----------
            a : float
            """

    assert numpydoc_parameters(Documented.__init__.__doc__) == {"a"}


@pytest.mark.parametrize(("where", "record"), PUBLIC_RECORDS, ids=[r[0] for r in PUBLIC_RECORDS])
def test_every_field_of_a_public_record_is_documented(where, record):
    fields = {f.name for f in dataclasses.fields(record) if not f.name.startswith("_")}
    documented = numpydoc_parameters(record.__doc__, ("Attributes", "Parameters", "Other Parameters"))
    missing = sorted(fields - documented)
    assert not missing, f"{where}: fields without an entry in its docstring's 'Attributes': {missing}"
    properties = {n for n, v in inspect.getmembers(record) if isinstance(v, property)}
    stale = sorted(documented - fields - properties)
    assert not stale, f"{where}: documented attributes it does not have: {stale}"


# "in [0, 16]", "in (0, 1e9]": a range stated in an entry, as the convention writes it.
_NUMBER = r"-?(?:\d[\d.]*(?:e[+-]?\d+)?|inf)"
_INTERVAL = re.compile(rf"\bin ([\[(])\s*({_NUMBER})\s*,\s*({_NUMBER})\s*([\])])")


def stated_ranges(text: str) -> list[tuple[bool, float, float, bool]]:
    """``(lo_open, lo, hi, hi_open)`` of each "in [lo, hi]" in ``text``."""
    return [(lo == "(", float(a), float(b), hi == ")") for lo, a, b, hi in _INTERVAL.findall(text)]


def _as_range(bound) -> tuple[bool, float, float, bool]:
    return (bound.lo_open, float(bound.lo), float(bound.hi), bound.hi_open)


def test_stated_ranges_reads_the_conventions_spelling():
    text = "Weight; in (0, 1e9].  Steps, in [2, 500] (default 20); T / N must be in [1e-3, 1] s; within (-80, 80) deg"
    assert stated_ranges(text) == [(True, 0.0, 1e9, False), (False, 2.0, 500.0, False), (False, 1e-3, 1.0, False)]


def _bounded_entries():
    """``(where, entry text, the field's or argument's bound)`` of each documented bounded number."""
    from pnmpc import _bounds, _fields

    for where, record in PUBLIC_RECORDS:
        entries = numpydoc_entries(record.__doc__, ("Attributes", "Parameters", "Other Parameters"))
        for name, spec in _fields.field_specs(record).items():
            if spec.bound is not None and name in entries:
                yield f"{where}.{name}", entries[name], spec.bound
    # NMPC's plain arguments take the scenario keys' ranges (pnmpc.controller: check_argument)
    import pnmpc

    entries = numpydoc_entries(pnmpc.NMPC.__doc__) | numpydoc_entries(pnmpc.NMPC.__init__.__doc__)
    for name in ("n_features", "horizon_steps", "horizon_s"):
        yield f"pnmpc.NMPC({name})", entries[name], _bounds.BOUNDS[f"controller.{name}"]


BOUNDED_ENTRIES = list(_bounded_entries())


def test_ranges_are_stated_in_enough_entries_to_check():
    stating = [where for where, text, _ in BOUNDED_ENTRIES if stated_ranges(text)]
    assert len(stating) >= 20, stating  # a broken pattern would make the next test vacuous


@pytest.mark.parametrize(("where", "text", "bound"), BOUNDED_ENTRIES, ids=[e[0] for e in BOUNDED_ENTRIES])
def test_a_range_an_entry_states_is_the_codes(where, text, bound):
    """The first "in [lo, hi]" of a bounded number's entry is its bound (a later one may be another rule's)."""
    ranges = stated_ranges(text)
    if ranges:
        assert ranges[0] == _as_range(bound), (
            f"{where}: the docstring says {ranges[0]}, the code's range is {bound.text()}"
        )


def test_the_top_level_names_resolve_and_dir_lists_them():
    import pnmpc

    for name in pnmpc.__all__:
        assert getattr(pnmpc, name) is not None, name
    import pnmpc.sim  # a subpackage once imported is listed

    listed = set(dir(pnmpc))
    assert set(pnmpc.__all__) <= listed and {"__version__", "sim"} <= listed
    assert not {"Any", "annotations", "types"} & listed  # this file's helpers are not the API
    # the choices and option records the README spells at the top level
    assert {
        "InputBounds",
        "InputVariable",
        "FovConstraint",
        "NMPCOptions",
        "FormulationOptions",
        "RuntimeOptions",
    } <= set(pnmpc.__all__)
