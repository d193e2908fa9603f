"""acados's messages on the C stdout, sent to a file for the duration of a run.

acados reports QP failures with ``printf`` (e.g. "QP solver returned error
status 3"); the controller already turns each into a status and a fallback
that the log records, so a terminal (``pnmpc simulate``) or a campaign
worker would only interleave them.  The run's ``acados.log`` keeps them.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = ["c_stdout_to"]

#: Held while the C stdout is redirected: fd 1 belongs to the process, so two runs in one
#: multi-threaded process would swap each other's files (the campaign refuses such workers; this
#: also keeps a worker that joins a cluster later correct, at the price of running its runs one by one).
_C_STDOUT_LOCK = threading.RLock()


def _flush_c_stdio() -> None:
    """Flush C's stdio buffers: printf output still buffered must go where fd 1 pointed when it was written."""
    sys.stdout.flush()
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not Linux/glibc): nothing buffered there to lose
        pass


@contextlib.contextmanager
def c_stdout_to(path: str | Path) -> Iterator[None]:
    """Send what C code prints on fd 1 to ``path`` (appended; ``os.devnull`` drops it).

    Public as :func:`pnmpc.solver_messages_to`: acados prints a line for
    each failed QP (``SQP_RTI: QP solver returned error status 3 ...``);
    the step already reports it as its status and fallback.  ``simulate``
    sends them to the run's ``acados.log``; a loop of your own can do the
    same with ``with pnmpc.solver_messages_to("acados.log"): ...``.  The
    file descriptor is the process's, so Python's own ``print`` inside the
    block goes there too; one redirection at a time per process.  If
    ``path`` cannot be opened, nothing is redirected (the run matters more
    than its messages).

    Parameters
    ----------
    path : str or Path
        The file to append to (created if missing), or ``os.devnull``.
    """
    with _C_STDOUT_LOCK:
        _flush_c_stdio()
        saved = os.dup(1)
        try:
            fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError:
            os.close(saved)
            yield
            return
        try:
            os.dup2(fd, 1)
            os.close(fd)
            yield
        finally:
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)
