"""Ctrl-C (and SIGTERM) for the ``pnmpc`` command: a run interrupted once still closes its log and summary.

:func:`interrupt_once` installs the SIGINT handler for one command (and, for
the ``pnmpc`` program itself, the same for SIGTERM, which ``timeout``, ``kill``
and a batch scheduler's time limit send);
:func:`interrupts_received` says how many came (an error that escapes after
one is an interruption too).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time

__all__ = ["INTERRUPTS_TO_QUIT", "INTERRUPT_DEBOUNCE_S", "interrupt_once", "interrupts_received"]

_sigints = 0  # SIGINTs received while the current command runs (see interrupt_once)


#: After an interrupt, further SIGINTs within this time are ignored (a double Ctrl-C
#: must not cut short the closing of the log); a later one interrupts again.
INTERRUPT_DEBOUNCE_S = 1.0
#: This many SIGINTs in one command quit at once (the last resort; the CLI's status 130).
INTERRUPTS_TO_QUIT = 4


@contextlib.contextmanager
def interrupt_once(program: bool, exit_code: int):
    """SIGINT raises KeyboardInterrupt, debounced; the command ends with ``exit_code`` however often it comes.

    The first SIGINT raises KeyboardInterrupt.  Further ones within
    :data:`INTERRUPT_DEBOUNCE_S` of the last raise are ignored, so that the run
    can close its log and write its summary; a later one raises again (the
    first may have been swallowed inside a C callback); the
    :data:`INTERRUPTS_TO_QUIT`-th quits at once with ``exit_code``.  ``_sigints`` counts
    them: an exception that escapes after one (e.g. a ``SystemError`` when the
    interrupt hit Python code called back from C) is an interruption too.

    Parameters
    ----------
    program : bool
        True when ``main`` runs as the program (the ``pnmpc`` command): SIGTERM
        is handled as SIGINT is (a campaign stopped by SLURM's time limit
        still writes its table), and after an interrupt both stay ignored on
        exit, so the exiting interpreter is never killed by the signal.
        Otherwise (``main([...])`` called from Python, or no interrupt) the
        previous handler is restored.  Outside
        the main thread (where signals cannot be handled) nothing is installed.
    exit_code : int
        The status of the quit at the :data:`INTERRUPTS_TO_QUIT`-th SIGINT.
    """
    global _sigints
    _sigints = 0
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    last_raise = -math.inf
    owed = False  # a KeyboardInterrupt deferred out of a C callback

    def handler(signum, frame):
        global _sigints
        nonlocal last_raise, owed
        now = time.monotonic()
        if not owed:
            _sigints += 1
            if _sigints >= INTERRUPTS_TO_QUIT:
                with contextlib.suppress(Exception):
                    sys.stdout.flush()
                os._exit(exit_code)
            if now - last_raise < INTERRUPT_DEBOUNCE_S:
                os.write(2, b"pnmpc: interrupted again; closing the log (press Ctrl-C twice more to quit at once)\n")
                return
        if _in_c_callback(frame) and alarm_ok:
            # CasADi calls Python helpers from C and swallows what they raise:
            # raise a few ms later instead (SIGALRM runs this handler again).
            owed = True
            signal.setitimer(signal.ITIMER_REAL, 0.005)
            return
        owed = False
        last_raise = now
        raise KeyboardInterrupt

    def on_alarm(signum, frame):
        if owed:
            handler(signal.SIGINT, frame)

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except (ValueError, OSError):  # no signal handling here
        yield
        return
    previous_term = signal.signal(signal.SIGTERM, handler) if program else None
    alarm_ok = hasattr(signal, "setitimer") and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)
    previous_alarm = signal.signal(signal.SIGALRM, on_alarm) if alarm_ok else None
    try:
        yield
    finally:
        if alarm_ok:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous_alarm)
        # Exiting after an interrupt: ignore further SIGINTs.  (A Python handler
        # would not do: the interpreter's finalisation resets it to SIG_DFL, and
        # a Ctrl-C then would kill the exiting process by the signal.)
        signal.signal(signal.SIGINT, signal.SIG_IGN if program and _sigints else previous)
        if program:
            signal.signal(signal.SIGTERM, signal.SIG_IGN if _sigints else previous_term)


def _in_c_callback(frame, depth: int = 3) -> bool:
    """Whether ``frame`` may be Python code that CasADi's C layer called (it or a near caller is CasADi's)."""
    for _ in range(depth):
        if frame is None:
            return False
        if str(frame.f_globals.get("__name__", "")).startswith("casadi"):
            return True
        frame = frame.f_back
    return False


def interrupts_received() -> int:
    """SIGINTs (and the program's SIGTERMs) received while the current command runs (reset by :func:`interrupt_once`)."""
    return _sigints
