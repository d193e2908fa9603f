"""One thread at a time inside a controller: the guard of ``NMPC.step``, ``prepare``, ``feedback`` and ``reset``."""

from __future__ import annotations

import collections
import functools
import inspect
from typing import Any

from .errors import ConcurrentStepError

__all__ = ["exclusive", "new_token"]


def new_token() -> collections.deque:
    """The controller's idle token, for ``self._idle``: a one-slot deque whose pops and appends are atomic."""
    return collections.deque((True,))


def exclusive(method):
    """``method``, run holding the controller's token: a call from a second thread meanwhile raises.

    The C step runs with the GIL released on the controller's one buffer (and
    ``reset`` inside acados's memory), so two threads inside one controller
    would crash the process.  The guard takes the one token of
    ``self._idle``, a deque (its pops and appends are atomic), and gives it
    back on return.  Measured on ``step()`` (quad_x, N = 20, P = 1; guarded
    and unguarded calls interleaved, 4000-10000 steps of ~200 us a run):
    +0.02-0.55 us at the median (the larger with the other core busy).  A
    non-blocking ``threading.Lock`` costs +0.7-1.4 us there (its ``acquire``
    parses its arguments, on cold caches after the C step), a ``*args,
    **kwargs`` wrapper +0.4-1.7 us: the wrapper is generated with the
    method's own parameters.
    """
    params = list(inspect.signature(method).parameters.values())[1:]
    plain = all(p.kind is p.POSITIONAL_OR_KEYWORD for p in params)
    args = "".join(f", {p.name}" for p in params) if plain else ", *args, **kwargs"
    source = (
        f"def guarded(self{args}):\n"
        "    _idle = self._idle\n"
        "    try:\n"
        "        _idle.pop()\n"
        "    except IndexError:\n"
        "        raise _concurrent_call(_method.__name__) from None\n"
        "    try:\n"
        f"        return _method(self{args})\n"
        "    finally:\n"
        "        _idle.append(True)\n"
    )
    scope = {"_method": method, "_concurrent_call": _concurrent_call}
    exec(source, scope)  # noqa: S102 - a fixed template over the method's own parameter names
    guarded: Any = functools.wraps(method)(scope["guarded"])
    guarded.__defaults__ = method.__defaults__
    return guarded


def _concurrent_call(name: str) -> ConcurrentStepError:
    return ConcurrentStepError(
        f"NMPC.{name}() was called while another thread is inside the same controller "
        "(step, prepare, feedback or reset); a controller is not thread-safe: use one per thread "
        "or serialise the calls"
    )
