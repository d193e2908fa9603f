"""The shared core of pnmpc's YAML validators (platform and scenario files).

Every error names the file and the dotted key, and says what is allowed.  A
value from the file is shown only through :func:`pnmpc.errors.short_repr`, and
every physical number is checked against its range in :mod:`pnmpc._bounds`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Set
from typing import Any

from ._bounds import BOUNDS, Bound, FieldValueError, check_number, vector3
from ._fields import check_value, field_specs, required_keys, section_keys
from .errors import PnmpcError, short_repr

#: The longest ``name`` of a scenario, platform or campaign file (letters, digits, '_' and '-': a folder name too).
MAX_NAME_LENGTH = 64
#: The longest ``description`` of a scenario or campaign file, characters.
MAX_DESCRIPTION_LENGTH = 500
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def name_problem(value: Any) -> str | None:
    """Why ``value`` cannot be a file's ``name``, or None when it can."""
    if isinstance(value, str) and _NAME.match(value) and len(value) <= MAX_NAME_LENGTH:
        return None
    reason = f"must be 1 to {MAX_NAME_LENGTH} letters, digits, '_' and '-' only, got {short_repr(value)}"
    return reason + _quote_hint(value)


def _quote_hint(value: Any) -> str:
    """What YAML made of an unquoted word that is not text (``1234``, ``no``, ``1e5``), and the cure."""
    if isinstance(value, bool):
        return " (YAML reads an unquoted yes/no/true/false/on/off as a boolean: quote it)"
    if isinstance(value, (int, float)):
        return f" (YAML reads it as {'a number' if isinstance(value, float) else 'an integer'}: quote it)"
    return ""


def description_problem(value: Any) -> str | None:
    """Why ``value`` cannot be a file's ``description``, or None when it can."""
    if isinstance(value, str) and len(value) <= MAX_DESCRIPTION_LENGTH:
        return None
    return f"must be a string of at most {MAX_DESCRIPTION_LENGTH} characters, got {short_repr(value)}"


def name_and_description(data: Mapping, fail) -> tuple[str, str]:
    """A file's ``name`` and ``description`` (default ``""``), or ``fail(key, reason)`` raised."""
    for key, value, problem in (
        ("name", data["name"], name_problem),
        ("description", data.get("description", ""), description_problem),
    ):
        if reason := problem(value):
            raise fail(key, reason)
    return data["name"], data.get("description", "")


def key_text(key: Any) -> str:
    """A key written by the user, as shown in a message (bounded)."""
    if isinstance(key, str) and key.isprintable():
        return key if len(key) <= 60 else key[:57] + "..."
    return short_repr(key, 40)  # quoted, with escapes: a newline in a key never splits the message


class KeyedParser:
    """Checks of raw ``yaml.safe_load`` values; subclasses set :attr:`error`."""

    error: type[PnmpcError] = PnmpcError

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str) -> PnmpcError:
        return self.error(f"{self.source}: key '{key}': {message}")

    def mapping(self, value: Any, key: str, allowed: Set[str], required: Set[str] = frozenset()) -> Mapping:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a mapping, got {type(value).__name__}")
        unknown = sorted(key_text(k) for k in value if not (isinstance(k, str) and k in allowed))
        if unknown:
            where = f"{key}.{unknown[0]}" if key else unknown[0]
            raise self.fail(where, f"unknown key; allowed keys: {', '.join(sorted(allowed))}")
        missing = sorted(set(required) - set(value))
        if missing:
            where = f"{key}.{missing[0]}" if key else missing[0]
            raise self.fail(where, "missing required key")
        return value

    def record(
        self,
        cls: type,
        value: Any,
        key: str,
        *,
        extra: Set[str] = frozenset(),
        values: Mapping[str, Any] | None = None,
    ) -> Any:
        """Build the record ``cls`` from the section ``value`` at ``key``.

        The section's keys are the record's fields (:func:`pnmpc._fields.section_keys`)
        plus ``extra`` (keys the caller reads itself); the record checks the
        values, and its error is reported at the file's key.

        Parameters
        ----------
        cls : dataclass type
            E.g. :class:`pnmpc.sim.scenario_records.CameraConfig`.
        value : object
            The raw section.
        key : str
            The section's dotted key (``""`` for the top level).
        extra : set of str
            Other allowed keys; not passed to ``cls``.
        values : mapping, optional
            Arguments that replace or complete the section's (e.g. values the
            caller converted).

        Raises
        ------
        PnmpcError
            The parser's :attr:`error`, naming ``key.<field>``.
        """
        own = section_keys(cls)
        raw = self.mapping(value, key, own | set(extra), required_keys(cls) - set(values or ()))
        kwargs = {k: v for k, v in raw.items() if k in own}
        kwargs.update(values or {})
        try:
            return cls(**kwargs)
        except PnmpcError as exc:
            if exc.field is None:
                raise self.fail(key, str(exc)) from None
            raise self.fail(f"{key}.{exc.field}" if key else exc.field, exc.reason) from None

    def field_value(self, cls: type, name: str, value: Any, key: str) -> Any:
        """``value`` checked as the field ``name`` of ``cls`` is (before the record is built)."""
        try:
            return check_value(field_specs(cls)[name], value, name)
        except FieldValueError as exc:
            raise self.fail(key + exc.field[len(name) :], exc.reason) from None

    def quantity(self, value: Any, key: str, name: str | Bound | None = None) -> float:
        """A number inside its physical range (:data:`pnmpc._bounds.BOUNDS`).

        Parameters
        ----------
        value : object
            The raw value from the file.
        key : str
            Its dotted key, for the message.
        name : str or Bound, optional
            The entry of the bounds table; ``key`` if None.

        Raises
        ------
        PnmpcError
            The parser's :attr:`error`, e.g. ``key 'mass': must be in
            [0.001, 1000] kg, got 1e+308``.
        """
        b = name if isinstance(name, Bound) else BOUNDS[key if name is None else name]
        x, reason = check_number(value, b)
        if reason is not None:
            raise self.fail(key, f"{reason}, got {short_repr(value)}")
        return x  # type: ignore[return-value]

    def quantities(self, value: Any, key: str, name: str | Bound | None = None, length: int = 3) -> list[float]:
        """A list of ``length`` numbers, each inside the range of ``name``."""
        b = name if isinstance(name, Bound) else BOUNDS[key if name is None else name]
        try:
            return list(vector3(value, b, "", length=length))
        except FieldValueError as exc:
            raise self.fail(key + exc.field, exc.reason) from None
