"""Absolute-deadline sleeping on CLOCK_MONOTONIC (clock_nanosleep, TIMER_ABSTIME).

time.sleep() takes a duration: computing it from a deadline adds the time the
computation itself takes and lets errors accumulate. An absolute deadline does not drift.
"""

from __future__ import annotations

import ctypes
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True)
_nanosleep = _libc.clock_nanosleep
_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
_ts = _Timespec()
_ts_ref = ctypes.byref(_ts)


def now_ns() -> int:
    return time.monotonic_ns()


def sleep_until_ns(deadline_ns: int) -> None:
    """Sleep until CLOCK_MONOTONIC reaches ``deadline_ns`` (returns at once if past)."""
    _ts.tv_sec, _ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
    while _nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _ts_ref, None) == 4:  # EINTR: sleep on
        pass
