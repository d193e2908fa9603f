"""Run identity: the hash of a run's resolved scenario.

A run's folder is named by :func:`run_id_of`, so that ``--resume`` finds the
runs that already finished, and a changed axis value changes the names of
exactly the runs it touches.  The hash covers what decides the run's outcome:

* the resolved scenario mapping (base scenario, every override, the seed and
  the duration), as canonical JSON (:func:`canonical_json`): keys sorted, and
  a number written by its value, not its type (``2`` and ``2.0`` are the same
  run) and exactly (seeds ``2**63 - 1`` and ``2**63 - 2`` are two runs);
* the content of the platform file it names, if it names a file (a preset
  is identified by its name: it ships with the package);
* the test-only fault, if any.

It does not cover whether logs or plots are written, nor the pnmpc version
(a run records its version in ``run.json``; start a fresh ``--out`` after an
upgrade that changes results).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

__all__ = ["RUN_ID_LENGTH", "canonical_json", "run_id_of"]

#: Hex digits of a run id (64 bits: no collision among millions of runs).
RUN_ID_LENGTH = 16


#: Integers of at most this magnitude are exact as floats: they are hashed as floats, as they were
#: before larger ones were told apart, so that the ids of existing campaigns stay the same.
_EXACT_FLOAT_INT = 2**53


def _number(value: int | float) -> int | float:
    """A number by its value: an integer-valued one beyond 2**53 as its exact int, any other as a float."""
    if isinstance(value, float):
        if not value.is_integer() or abs(value) <= _EXACT_FLOAT_INT:  # also inf and nan
            return value
        return int(value)
    return float(value) if abs(value) <= _EXACT_FLOAT_INT else value


def _normal(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return _number(value)
    if isinstance(value, dict):
        return {str(k): _normal(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_normal(v) for v in value]
    return str(value)  # a YAML date, say: hashed as its text


def canonical_json(data: Any) -> str:
    """``data`` as JSON with sorted keys, each number by its value and exactly.

    A number of magnitude at most 2**53 is written as a float (``2`` and
    ``2.0`` both as ``2.0``); an integer-valued one beyond that as its exact
    integer (``2**63 - 1``, and ``2.0**60`` as ``1152921504606846976``), so
    that two different integers never share a text.
    """
    return json.dumps(_normal(data), sort_keys=True, separators=(",", ":"), allow_nan=True)


def _platform_text(data: dict, base_dir: Path | None) -> str:
    from ..platform import PlatformPreset

    spec = data.get("platform")
    if not isinstance(spec, str) or spec in {p.value for p in PlatformPreset}:
        return ""
    path = Path(spec).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError):
        return ""  # the scenario parser has refused it already


def run_id_of(scenario_data: dict, base_dir: Path | None, fault: str | None = None) -> str:
    """The run id of a resolved scenario mapping (16 hex digits).

    Parameters
    ----------
    scenario_data : dict
        The run's resolved scenario mapping (seed and duration included), hashed as :func:`canonical_json`.
    base_dir : Path or None
        Where a relative ``platform`` file path resolves (the current directory if None); that file's
        text is hashed too (nothing for a preset, or a file that cannot be read).
    fault : str or None, optional
        The test-only fault's name (e.g. ``"raise"``); hashed only if not empty.
    """
    h = hashlib.sha256()
    h.update(canonical_json(scenario_data).encode())
    h.update(b"\0platform\0" + _platform_text(scenario_data, base_dir).encode())
    if fault:
        h.update(b"\0fault\0" + fault.encode())
    return h.hexdigest()[:RUN_ID_LENGTH]
