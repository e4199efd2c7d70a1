"""SIGINT and SIGTERM in the main process of ``run`` and ``slam`` (docs/robustness.md).

``handling()`` turns both into ``Interrupted`` (a ``KeyboardInterrupt`` that knows its signal and
its exit status: 130 for SIGINT, 143 for SIGTERM). Inside ``critical()`` (a finished run being
moved into the result store) a signal is held until the block ends, so that a run that finished is
kept whole. Workers ignore SIGINT: the main process decides, and stops them itself.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """The process got SIGINT or SIGTERM."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


_state = {"critical": 0, "pending": None}


def _handler(signum, frame):
    if _state["critical"]:
        _state["pending"] = signum
        return
    _state["raised"] = signum  # an interrupt raised inside a compiled kernel comes back as another error
    raise Interrupted(signum)


def raised() -> int | None:
    """The signal this process's handler turned into ``Interrupted``, if any (numba returns an
    interrupt that lands inside a kernel as a SystemError: the caller re-raises it as this)."""
    return _state.get("raised")


@contextmanager
def handling():
    """Within the block, SIGINT and SIGTERM raise ``Interrupted`` in the main thread (elsewhere, and
    off the main thread, it does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["raised"] = None
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def critical():
    """Hold SIGINT and SIGTERM until the block ends (then raise ``Interrupted`` for the held one)."""
    _state["critical"] += 1
    try:
        yield
    finally:
        _state["critical"] -= 1
        if not _state["critical"] and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            raise Interrupted(signum)


def exit_code(e: BaseException) -> int:
    """The exit status for an interruption: 128 + its signal (130 for a plain KeyboardInterrupt)."""
    return getattr(e, "exit_code", 130)
