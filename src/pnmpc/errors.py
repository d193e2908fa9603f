"""Typed exceptions raised by pnmpc.

Every user-facing error derives from :class:`PnmpcError`, so a caller (and the
command line) can tell bad input apart from a bug.
"""

from __future__ import annotations


class PnmpcError(Exception):
    """Base class of every error that pnmpc raises on purpose."""


class PlatformError(PnmpcError, ValueError):
    """A platform description is malformed, inconsistent or cannot hover."""


class ScenarioError(PnmpcError, ValueError):
    """A scenario file or scenario option is malformed."""


class CameraConfigError(PnmpcError, ValueError):
    """A camera parameter is missing or outside its allowed range."""


class ControllerArgumentError(PnmpcError, ValueError):
    """An argument given to the NMPC at construction or at ``step()`` is invalid."""


class ConcurrentStepError(ControllerArgumentError):
    """A second thread called into an ``NMPC`` while another thread was inside it.

    A controller shares one buffer with its C step, which runs with the GIL
    released, so it serves one thread at a time: use one controller per
    thread, or serialise the calls.  ``step()``, ``prepare()``, ``feedback()``
    and ``reset()`` take a per-controller token without blocking.
    """


class SolverBuildError(PnmpcError, RuntimeError):
    """The acados solver could not be generated, compiled or loaded."""
