"""Typed exceptions raised by pnmpc, and the one helper that shows user data in their messages.

Every user-facing error derives from :class:`PnmpcError`, so a caller (and the
command line) can tell bad input apart from a bug.  A value taken from the user
is shown in a message only through :func:`short_repr`, which is bounded in
length and in work (a huge, deeply nested, recursive or alias-shared structure
is summarised by its type and size, never expanded).
"""

from __future__ import annotations

import datetime
import enum
from typing import Any

__all__ = [
    "CameraConfigError",
    "CameraTimeError",
    "CampaignError",
    "ConcurrentStepError",
    "ControllerArgumentError",
    "LogFormatError",
    "MotionConfigError",
    "PlatformError",
    "PnmpcError",
    "PredictorConfigError",
    "PredictorNotInitializedError",
    "ScenarioError",
    "SimulationDivergedError",
    "SolverBuildError",
    "StepperUnavailable",
    "short_repr",
]


class PnmpcError(Exception):
    """Base class of every error that pnmpc raises on purpose.

    Parameters
    ----------
    message : str
        The whole message (one line).
    field : str, optional
        The offending field of a record (e.g. ``"rate_hz"`` of
        :class:`pnmpc.sim.scenario.CameraConfig`, ``"position[1]"`` for one
        entry of a vector), when there is one.
    reason : str, optional
        The message without the record's name in front (what a file parser
        shows after its own key); ``message`` if not given.
    """

    def __init__(self, message: str = "", *, field: str | None = None, reason: str | None = None):
        super().__init__(message)
        self.field = field
        self.reason = message if reason is None else reason


class PlatformError(PnmpcError, ValueError):
    """A platform description is malformed, inconsistent or cannot hover."""


class ScenarioError(PnmpcError, ValueError):
    """A scenario file or scenario option is malformed."""


class CampaignError(PnmpcError, ValueError):
    """A campaign file or campaign option is malformed, or a campaign folder cannot be used."""


class CameraConfigError(PnmpcError, ValueError):
    """A camera parameter is missing or outside its allowed range."""


class ControllerArgumentError(PnmpcError, ValueError):
    """An argument given to the NMPC at construction or at ``step()`` is invalid.

    ``field`` names the offending field of an options record (e.g.
    ``"position"`` of :class:`pnmpc.weights.CostWeights`), when there is one.
    """


class ConcurrentStepError(ControllerArgumentError):
    """A second thread called into an ``NMPC`` while another thread was inside it.

    A controller shares one buffer with its C step, which runs with the GIL
    released, so it serves one thread at a time: use one controller per
    thread, or serialise the calls.  ``step()``, ``prepare()``, ``feedback()``
    and ``reset()`` take a per-controller token without blocking.
    """


class SolverBuildError(PnmpcError, RuntimeError):
    """The acados solver could not be generated, compiled or loaded."""


class StepperUnavailable(SolverBuildError):
    """The CPython binding of the C step cannot be built here (the reason is the message)."""


class LogFormatError(PnmpcError, ValueError):
    """A run log (``log.csv``) or run summary cannot be read: missing, malformed or too large."""


class MotionConfigError(PnmpcError, ValueError):
    """A feature motion parameter is malformed or outside its allowed range."""


class CameraTimeError(PnmpcError, ValueError):
    """The camera was polled with a time earlier than a previous poll."""


class PredictorConfigError(PnmpcError, ValueError):
    """A predictor argument or a measurement given to it is invalid."""


class PredictorNotInitializedError(PnmpcError, RuntimeError):
    """The predictor was queried before it was initialised or got a measurement."""


class SimulationDivergedError(PnmpcError, RuntimeError):
    """The plant left the range where the simulation means anything (NaN, flipped over)."""


# --------------------------------------------------------------------------- short_repr

#: Default length limit of :func:`short_repr`, in characters.
SHORT_REPR_LIMIT = 60
_MAX_DEPTH = 3  # container levels rendered; deeper ones show as [...] / {...}
_MAX_ITEMS = 4  # items rendered per container


def short_repr(value: Any, limit: int = SHORT_REPR_LIMIT) -> str:
    """A ``repr``-like text of ``value`` of at most about ``limit`` characters.

    The work is bounded too: at most a few items per container and a few
    levels are visited, strings are cut before they are escaped, and very
    large integers are described by their number of digits (their decimal
    text is never built).  A container that does not fit is shown by a prefix
    and its type and size, e.g. ``[[[...], [...], ...], ...] (list of 9 items)``,
    so a recursive or alias-shared ("billion laughs") structure costs no more
    than a small one.  Objects of other types show as ``<TypeName>``.

    Parameters
    ----------
    value : object
        Anything (typically a raw value from a YAML file or an API argument).
    limit : int
        Maximum length of the text, in characters (at least 20).

    Returns
    -------
    str
    """
    limit = max(20, int(limit))
    text = _render(value, 0, limit)
    if len(text) <= limit:
        return text
    size = _size_note(value)
    room = max(8, limit - len(size) - 4)
    return f"{text[:room]}... {size}" if size else f"{text[: limit - 3]}..."


def _size_note(value: Any) -> str:
    if isinstance(value, (list, tuple, set, frozenset, dict)):
        return f"({type(value).__name__} of {len(value)} items)"
    if isinstance(value, (str, bytes)):
        return f"({type(value).__name__} of length {len(value)})"
    return ""


def _render(value: Any, depth: int, budget: int) -> str:
    """The text of ``value``, stopping once ``budget`` characters are exceeded."""
    if value is None or isinstance(value, bool):
        return repr(value)
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, int):
        if abs(value).bit_length() <= 128:  # up to 39 digits: shown as they are
            return repr(int(value))
        digits = int(abs(value).bit_length() * 0.30103) + 1
        return f"<{'-' if value < 0 else ''}integer of about {digits} digits>"
    if isinstance(value, str):
        return repr(value[: budget + 1])
    if isinstance(value, bytes):
        return repr(value[: budget + 1])
    if isinstance(value, enum.Enum):
        return f"{type(value).__name__}.{str(value.name)[:budget]}"
    if isinstance(value, (datetime.date, datetime.time, datetime.timedelta)):
        return repr(value)[: budget + 1]
    np = _numpy()
    if np is not None:
        if isinstance(value, np.generic) and value.size == 1 and value.dtype.kind in "biuf":
            return _render(value.item(), depth, budget)
        if isinstance(value, np.ndarray):
            if value.size <= _MAX_ITEMS * 2 and value.ndim <= 2 and value.dtype.kind in "biuf":
                return _render(value.tolist(), depth, budget)
            return f"<ndarray of shape {value.shape}, dtype {value.dtype}>"
    if isinstance(value, (list, tuple, set, frozenset)):
        opening, closing = "[]" if isinstance(value, list) else "()" if isinstance(value, tuple) else "{}"
        if depth >= _MAX_DEPTH:
            return f"{opening}...{closing}" if len(value) else f"{opening}{closing}"
        items = value if isinstance(value, (list, tuple)) else _first(value, _MAX_ITEMS + 1)
        parts: list[str] = []
        used = 2
        for i, item in enumerate(items):
            if i >= _MAX_ITEMS or used > budget:
                parts.append("...")
                break
            part = _render(item, depth + 1, budget - used)
            parts.append(part)
            used += len(part) + 2
        if isinstance(value, tuple) and len(value) == 1:
            return f"({parts[0]},)"
        return opening + ", ".join(parts) + closing
    if isinstance(value, dict):
        if depth >= _MAX_DEPTH:
            return "{...}" if value else "{}"
        parts = []
        used = 2
        for i, (k, v) in enumerate(_first(value.items(), _MAX_ITEMS + 1)):
            if i >= _MAX_ITEMS or used > budget:
                parts.append("...")
                break
            key = _render(k, _MAX_DEPTH, budget - used)
            part = f"{key}: {_render(v, depth + 1, budget - used - len(key))}"
            parts.append(part)
            used += len(part) + 2
        return "{" + ", ".join(parts) + "}"
    return f"<{type(value).__name__}>"


def _first(iterable, n: int) -> list:
    out: list = []
    for item in iterable:
        if len(out) >= n:
            break
        out.append(item)
    return out


def _numpy():
    import sys

    return sys.modules.get("numpy")


# --------------------------------------------------------------------------- rendered camera (issue #13)
# Appended here (not in the list above) so that concurrent edits of this module merge cleanly.


class MissingExtraError(PnmpcError, ImportError):
    """An optional dependency is not installed; the message names the pip extra that brings it."""


class RenderingUnavailableError(PnmpcError, RuntimeError):
    """No offscreen OpenGL context can be made here; the message names the missing library (libEGL / libOSMesa)."""


class TagDetectionError(PnmpcError, ValueError):
    """An AprilTag texture or detector argument (tag size, pixels per cell, image shape) is out of range."""


__all__ += ["MissingExtraError", "RenderingUnavailableError", "TagDetectionError"]
