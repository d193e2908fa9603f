"""The shared core of pnmpc's YAML validators (platform and scenario files).

Every error names the file and the dotted key, and says what is allowed.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from .errors import PnmpcError


class KeyedParser:
    """Checks of raw ``yaml.safe_load`` values; subclasses set :attr:`error`."""

    error: type[PnmpcError] = PnmpcError

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str) -> PnmpcError:
        return self.error(f"{self.source}: key '{key}': {message}")

    def mapping(self, value: Any, key: str, allowed: set[str], required: set[str] = frozenset()) -> Mapping:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a mapping, got {type(value).__name__}")
        unknown = sorted(set(map(str, value)) - allowed)
        if unknown:
            where = f"{key}.{unknown[0]}" if key else unknown[0]
            raise self.fail(where, f"unknown key; allowed keys: {', '.join(sorted(allowed))}")
        missing = sorted(set(required) - set(value))
        if missing:
            where = f"{key}.{missing[0]}" if key else missing[0]
            raise self.fail(where, "missing required key")
        return value

    def number(
        self, value: Any, key: str, unit: str = "", *, positive: bool = False, nonneg: bool = False,
        below: float | None = None,
    ) -> float:
        u = f" {unit}" if unit else ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number{u}, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and x <= 0:
            raise self.fail(key, f"must be > 0{u}, got {value!r}")
        if nonneg and x < 0:
            raise self.fail(key, f"must be >= 0{u}, got {value!r}")
        if below is not None and x >= below:
            raise self.fail(key, f"must be < {below:g}{u}, got {value!r}")
        return x
