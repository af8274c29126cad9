"""Signals as exceptions, and blocks of code they must not break into.

``lcons run`` maps SIGTERM and SIGHUP to :class:`Terminated` (a ``KeyboardInterrupt``, so a run
stops as on Ctrl-C and keeps its trace, marked ``interrupted``). :func:`deferred` holds every
Python-level signal handler back until the end of a block: the trace writer wraps its HDF5 calls
in it, because an exception raised inside HDF5's I/O callbacks would leave the file half-written.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: signals lcons stops on; SIGINT keeps Python's own handler (KeyboardInterrupt)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal other than SIGINT."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def signal_of(exc: BaseException) -> int:
    """The signal behind an interrupt: SIGINT for a plain KeyboardInterrupt."""
    return exc.signum if isinstance(exc, Terminated) else signal.SIGINT


def _raise_terminated(signum, frame):
    raise Terminated(signum)


def install_stop_handlers() -> None:
    """SIGTERM and SIGHUP raise :class:`Terminated` (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _raise_terminated)


@contextmanager
def deferred() -> Iterator[None]:
    """Run the block with Python-level stop handlers held back; call the first one that fired after it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers run in the main thread only: nothing can break into this one
        return
    pending: list[tuple[int, object]] = []
    saved = {}
    for sig in STOP_SIGNALS:
        handler = signal.getsignal(sig)
        if callable(handler):
            saved[sig] = handler
            signal.signal(sig, lambda signum, frame: pending.append((signum, frame)))
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        if pending:
            signum, frame = pending[0]
            saved[signum](signum, frame)
