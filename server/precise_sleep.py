"""Sleeping until an absolute time on the monotonic clock, as a control loop must.

`time.sleep(deadline - now)` sleeps a *relative* time computed a moment earlier: a
preemption between reading the clock and sleeping adds itself to the sleep. Linux's
clock_nanosleep with TIMER_ABSTIME wakes at the deadline whatever happened before the
call, on the clock `time.monotonic` reads (CLOCK_MONOTONIC). The thread's timer slack
(50 µs by default, the kernel's licence to wake it late so as to batch wake-ups) is set
to `SLACK_NS` for the thread that asks. Elsewhere the relative sleep is the fallback.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import sys
import time

SLACK_NS = 10_000  # 10 µs: a 10 ms control period cares; fewer batched wake-ups do not
_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int,
                                         ctypes.POINTER(_Timespec), ctypes.c_void_p]
        return libc
    except (OSError, AttributeError):
        return None


_LIBC = _libc()


def tighten_timer_slack() -> None:
    """Wake-ups of the calling thread no later than SLACK_NS after their time (Linux)."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(SLACK_NS), 0, 0, 0)


def sleep_until(deadline_s: float) -> None:
    """Return at `deadline_s` on the `time.monotonic` clock (at once if it has passed)."""
    if _LIBC is None:
        remaining = deadline_s - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        return
    seconds = int(deadline_s)
    when = _Timespec(seconds, int((deadline_s - seconds) * 1e9))
    # a signal interrupts the sleep (EINTR): Python's handler runs, then sleep on
    while _LIBC.clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(when),
                                None) == errno.EINTR:
        pass
