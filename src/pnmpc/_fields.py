"""Record fields that declare their range once: :func:`quantity`, :func:`choice`, :func:`flag`, :func:`check_fields`.

A record declares the range of each of its fields once, as field metadata::

    rate_hz: float = quantity("camera.rate_hz", default=60.0)

and calls ``check_fields(self)`` in ``__post_init__``.  The same check then
serves the Python API (``CameraConfig(rate_hz=0)``) and the file parsers,
which map the error's ``field`` and ``reason`` to the file's key.  The ranges
themselves, and the checks of a plain number or vector, are in
:mod:`pnmpc._bounds`.
"""

from __future__ import annotations

import enum
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, TypeVar, dataclass_transform

from ._bounds import BOUNDS, Bound, FieldValueError, argument_reason, check_number, vector3

__all__ = [
    "FieldSpec",
    "check_fields",
    "check_value",
    "choice",
    "field_specs",
    "flag",
    "not_a_key",
    "quantity",
    "record",
    "record_error",
    "required_keys",
    "section_keys",
]

_SPEC = "pnmpc.field"


@dataclass(frozen=True)
class FieldSpec:
    """What one record field accepts (see :func:`quantity`, :func:`choice`, :func:`flag`).

    Attributes
    ----------
    bound : Bound or None
        The range of a number (each entry of a vector).
    length : int or None
        For a vector: the number of entries.
    scalar_ok : bool
        A vector given as one number means that number three times.
    choices : type of Enum or None
        For a choice: the Enum (read and listed by :func:`pnmpc._choices.parse_choice`).
    optional : bool
        None is allowed (it means "the default of whatever uses the record").
    key : bool
        Whether a file section writes this field as a key of its own.
    boolean : bool
        A flag: only ``True`` or ``False`` (see :func:`flag`).
    """

    bound: Bound | None = None
    length: int | None = None
    scalar_ok: bool = False
    choices: type[enum.Enum] | None = None
    optional: bool = False
    key: bool = True
    boolean: bool = False


def _field(spec: FieldSpec, default: Any, default_factory: Any, compare: bool = True) -> Any:
    if default_factory is not MISSING:
        return field(default_factory=default_factory, compare=compare, metadata={_SPEC: spec})
    return field(default=default, compare=compare, metadata={_SPEC: spec})


def quantity(
    name: str | Bound,
    *,
    default: Any = MISSING,
    length: int | None = None,
    scalar_ok: bool = False,
    optional: bool = False,
    default_factory: Any = MISSING,
) -> Any:
    """A dataclass field holding a number (or ``length`` numbers) in the range ``name`` of :data:`BOUNDS`.

    Parameters
    ----------
    name : str or Bound
        The entry of :data:`BOUNDS` (or a bound of its own).
    default : object, optional
        The field's default (keyword-only, as :func:`dataclasses.field`'s, so
        that type checkers see which fields are required).
    length : int, optional
        A vector of this many numbers (stored as a tuple of float).
    scalar_ok : bool
        A vector may be given as one number (repeated).
    optional : bool
        None is allowed.

    Returns
    -------
    dataclasses.Field
    """
    b = name if isinstance(name, Bound) else BOUNDS[name]
    spec = FieldSpec(bound=b, length=length, scalar_ok=scalar_ok, optional=optional)
    return _field(spec, default, default_factory)


def choice(enum_cls: type[enum.Enum], *, default: Any = MISSING, optional: bool = False) -> Any:
    """A dataclass field holding a member of ``enum_cls``.

    A file spells it by :func:`pnmpc._choices.choice_text` (its lower-case
    value); the member name of earlier files is still read, in any case.
    """
    return _field(FieldSpec(choices=enum_cls, optional=optional), default, MISSING)


def flag(*, default: Any = MISSING) -> Any:
    """A dataclass field holding ``True`` or ``False``."""
    return _field(FieldSpec(boolean=True), default, MISSING)


def not_a_key(*, default: Any = MISSING, default_factory: Any = MISSING, compare: bool = True) -> Any:
    """A dataclass field that a file section does not write as a key of its own (nothing to check)."""
    return _field(FieldSpec(key=False), default, default_factory, compare)


def section_keys(record_cls: Any) -> set[str]:
    """The keys of a record's file section: its fields, except those declared with :func:`not_a_key`."""
    return {f.name for f in fields(record_cls) if f.metadata.get(_SPEC, FieldSpec()).key}


def required_keys(record_cls: Any) -> set[str]:
    """The fields of a record without a default."""
    return {f.name for f in fields(record_cls) if f.default is MISSING and f.default_factory is MISSING}


def field_specs(record_cls: Any) -> dict[str, FieldSpec]:
    """The declared fields of a record class (or instance), by name."""
    return {f.name: f.metadata[_SPEC] for f in fields(record_cls) if _SPEC in f.metadata}


def check_value(spec: FieldSpec, value: Any, name: str) -> Any:
    """``value`` checked against ``spec`` and normalised (float, tuple of float, int, Enum member, bool).

    Raises
    ------
    FieldValueError
        Naming ``name`` (or ``name[i]``), with a reason that ends in
        ``got <short_repr(value)>``.
    """
    from .errors import short_repr

    if value is None and spec.optional:
        return None
    if spec.boolean:
        if not isinstance(value, bool):
            raise FieldValueError(name, f"must be true or false, got {short_repr(value)}")
        return value
    if spec.choices is not None:
        return _check_choice(spec, value, name)
    b = spec.bound
    assert b is not None
    if spec.length is None:
        x, reason = check_number(value, b)
        if reason is not None:
            raise FieldValueError(name, f"{reason}, got {short_repr(value)}")
        return int(value) if b.integer else x
    return vector3(value, b, name, scalar_ok=spec.scalar_ok, length=spec.length)


def _check_choice(spec: FieldSpec, value: Any, name: str) -> enum.Enum:
    from ._choices import parse_choice

    assert spec.choices is not None
    try:
        return parse_choice(spec.choices, value)
    except ValueError as exc:
        raise FieldValueError(name, str(exc)) from None


def check_fields(record: Any, where: str | None = None, error: type[Exception] | None = None) -> None:
    """Check and normalise every declared field of a frozen dataclass, in place.

    Call it from ``__post_init__``.

    Parameters
    ----------
    record : dataclass instance
        Its fields declared with :func:`quantity`, :func:`choice` or :func:`flag`.
    where : str, optional
        What the message calls the record; its class name if None.
    error : type of PnmpcError, optional
        What to raise; the record's ``error`` class attribute, else
        :class:`pnmpc.ControllerArgumentError`.

    Raises
    ------
    PnmpcError
        ``"<where>.<field>: <reason>"``, with ``field`` and ``reason`` set so
        that a file parser can name its own key instead.  A record whose class
        sets ``as_option = True`` (the NMPC's option records) is reported as
        the keyword argument it is: ``"option 'qp_tol' must be a number in
        (0, 1], got 0"``.
    """
    for name, spec in field_specs(record).items():
        if spec.bound is None and spec.choices is None and not spec.boolean:
            continue
        value = getattr(record, name)
        try:
            value = check_value(spec, value, name)
        except FieldValueError as exc:
            reason = exc.reason
            if getattr(record, "as_option", False) and spec.bound is not None and spec.length is None:
                reason = argument_reason(spec.bound, value)
            raise record_error(record, exc.field, reason, where, error) from None
        object.__setattr__(record, name, value)


def record_error(
    record: Any, field_name: str, reason: str, where: str | None = None, error: type[Exception] | None = None
) -> Exception:
    """The typed error of a record's field, as :func:`check_fields` raises it."""
    from .errors import ControllerArgumentError

    kind: Any = error or getattr(record, "error", None) or ControllerArgumentError
    if getattr(record, "as_option", False) and where is None:
        return kind(f"option {field_name!r} {reason}", field=field_name, reason=reason)
    label = where or type(record).__name__
    return kind(f"{label}.{field_name}: {reason}", field=field_name, reason=reason)


_T = TypeVar("_T")


@dataclass_transform(frozen_default=True, field_specifiers=(field, quantity, choice, flag, not_a_key))
def record(cls: type[_T]) -> type[_T]:
    """``@dataclass(frozen=True)`` that type checkers know takes :func:`quantity`, :func:`choice`,
    :func:`flag` and :func:`not_a_key` as field specifiers (with or without a default)."""
    return dataclass(frozen=True)(cls)
