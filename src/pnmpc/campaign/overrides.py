"""Dotted-path overrides of a scenario mapping, and parsing a run's scenario.

A campaign axis such as ``features.0.speed_end_mps`` is written into the base
scenario's YAML mapping (:func:`set_dotted`), which is then parsed like a
scenario file (:func:`parse_scenario`), so an override is validated exactly
like the same value in a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import PnmpcError
from ..sim.scenario import Scenario

__all__ = ["parse_scenario", "scenario_reason", "set_dotted"]


# --------------------------------------------------------------------------- scenarios


# Platforms by (spec, base_dir): a campaign's runs share one or two platforms, and parsing the
# platform file (pure-Python YAML and the hover check) is most of the cost of parsing a scenario.
_PLATFORMS: dict[tuple[str, str | None], Any] = {}
_PLATFORM_CACHE_SIZE = 32


def parse_scenario(data: dict, source: str, base_dir: Path | None) -> Scenario:
    """:meth:`Scenario.from_dict`, with the platform parsed once per process (the file's errors as usual)."""
    spec = data.get("platform")
    if isinstance(spec, str):
        key = (spec, str(base_dir) if base_dir else None)
        platform = _PLATFORMS.get(key)
        if platform is None:
            platform = Scenario.from_dict(data, source=source, base_dir=base_dir).platform
            if len(_PLATFORMS) >= _PLATFORM_CACHE_SIZE:
                _PLATFORMS.clear()
            _PLATFORMS[key] = platform
        data = {**data, "platform": platform}  # a shallow copy: the run's data (and its id) stay as written
    return Scenario.from_dict(data, source=source, base_dir=base_dir)


# --------------------------------------------------------------------------- dotted paths


def set_dotted(data: dict, key: str, value: Any) -> None:
    """Write ``value`` at the dotted path ``key`` of a nested mapping (in place).

    Missing mappings on the way are created; a list entry is addressed by
    its index and must exist.

    Raises
    ------
    KeyError
        With the reason, if the path runs through a value that is neither a
        mapping nor a list, or names a list entry that does not exist.
    """
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[:depth]) or "the scenario"
        if isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        elif isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise KeyError(f"'{where}' is a list of {len(node)}: '{part}' is not an index in [0, {len(node) - 1}]")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        else:
            raise KeyError(f"'{where}' is a {type(node).__name__}, not a mapping or a list")


def scenario_reason(exc: PnmpcError, sentinel: str) -> str:
    """A scenario parser's message without its ``<source>: `` prefix."""
    msg = str(exc)
    return msg[len(sentinel) + 2 :] if msg.startswith(sentinel + ": ") else msg
