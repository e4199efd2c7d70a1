"""A run's own peak memory: the resident set it reached above what the process held when the run
started, so a worker that ran a large run earlier does not pass that peak on to every later run.

At the start of a run the C allocator hands the memory that earlier runs freed back to the system
(glibc's ``malloc_trim``), so the run's allocations show in the resident set instead of reusing
pages the process already held (without it, a run after a larger one measured 6 MB where it
needs 26 MB). On Linux the kernel's peak-RSS mark (``VmHWM``) is then reset (writing 5 to
``/proc/self/clear_refs``) and read at the end of the run, which catches a peak inside a step. Where the mark
cannot be reset, the current RSS is sampled after every step (a peak inside one step is then
missed). Where there is no ``/proc`` at all the run records no peak.
"""
from __future__ import annotations

import re
from pathlib import Path

_STATUS = Path("/proc/self/status")


def _status_kb(field: str) -> int | None:
    try:
        m = re.search(rf"^{field}:\s+(\d+)\s+kB", _STATUS.read_text(), re.M)
    except OSError:
        return None
    return int(m.group(1)) if m else None


def _trim():
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to hand back
        pass


def _reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


class RunPeakMemory:
    """``start()`` before the run, ``sample()`` after each step, ``mb()`` at the end."""

    def __init__(self):
        self.base = None
        self.exact = False
        self.peak = None

    def start(self):
        _trim()
        self.base = _status_kb("VmRSS")
        self.exact = self.base is not None and _reset_peak()
        self.peak = self.base

    def sample(self):
        if self.base is not None and not self.exact:
            rss = _status_kb("VmRSS")
            if rss is not None:
                self.peak = max(self.peak, rss)

    def mb(self) -> float | None:
        if self.base is None:
            return None
        peak = _status_kb("VmHWM") if self.exact else self.peak
        if peak is None:
            return None
        return max(peak - self.base, 0) / 1024.0
