"""Signals as exceptions, and blocks of code they must not break into.

:func:`stop_handlers` (what ``lcons run`` and ``lcons sweep`` use) routes SIGINT, SIGTERM and
SIGHUP through one gate: outside a :func:`deferred` block they raise at once (``KeyboardInterrupt``,
or :class:`Terminated`, a ``KeyboardInterrupt`` too, so a run stops as on Ctrl-C and keeps its
trace); inside one they are held and raised when the outermost block ends. The trace writer wraps
its HDF5 calls in :func:`deferred`: an exception raised inside HDF5's I/O callbacks would leave
the file half-written. The gate is installed once and blocks only count, so no handler is ever
swapped while a signal can arrive.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: the signals lcons stops on
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal other than SIGINT."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def interrupt_for(name: str | None) -> KeyboardInterrupt:
    """The interrupt a stop signal raises, from its name (``"SIGTERM"``; None: SIGINT's)."""
    if name is None or name == "SIGINT":
        return KeyboardInterrupt()
    return Terminated(signal.Signals[name])


def signal_of(exc: BaseException) -> int:
    """The signal behind an interrupt: SIGINT for a plain KeyboardInterrupt."""
    return exc.signum if isinstance(exc, Terminated) else signal.SIGINT


_state = {"depth": 0, "pending": None}


def stopping() -> bool:
    """Whether a stop signal has been raised since the handlers were installed (libraries' threads
    may still be tearing down: lcons.sweep.engine quiets their logs then)."""
    return bool(_state.get("stopping"))


def _raise_for(signum: int) -> None:
    _state["stopping"] = True
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _gate(signum, frame) -> None:
    if _state["depth"] > 0:
        if _state["pending"] is None:
            _state["pending"] = signum
        return
    _raise_for(signum)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def stop_handlers() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP through the gate for the block's duration (main thread only)."""
    if not _main_thread():
        yield
        return
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    _state["stopping"] = False
    for sig in STOP_SIGNALS:
        signal.signal(sig, _gate)
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


@contextmanager
def deferred() -> Iterator[None]:
    """Hold stop signals that arrive during the block; raise the first one when the outermost block ends.

    Without :func:`stop_handlers`, Python's default SIGINT handler is replaced by the gate, which
    behaves the same outside these blocks; a handler of the caller's own is left alone.
    """
    if not _main_thread():
        yield  # handlers run in the main thread only: nothing can break into this one
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _gate)
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if _state["depth"] == 0 and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            _raise_for(signum)


def raise_pending() -> None:
    """Raise a held stop signal now, inside a :func:`deferred` block: for a wait there that must
    stay interruptible (a lock held by another process), before anything needs cleaning up."""
    if _state["pending"] is not None:
        signum, _state["pending"] = _state["pending"], None
        _raise_for(signum)
