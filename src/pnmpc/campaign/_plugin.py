"""A worker plugin of the local cluster (imported only where ``distributed`` is installed)."""

from __future__ import annotations

import contextlib
import signal

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["IgnoreInterrupt"]


class IgnoreInterrupt(WorkerPlugin):
    """Local workers ignore SIGINT: a Ctrl-C in the terminal reaches the whole process group,
    and it is the client's to handle (it records what finished and closes the cluster).
    Registered on the cluster, so a worker restarted after a crash ignores it too."""

    name = "pnmpc-ignore-sigint"

    def setup(self, worker) -> None:
        with contextlib.suppress(ValueError):  # not the main thread: leave it
            signal.signal(signal.SIGINT, signal.SIG_IGN)
