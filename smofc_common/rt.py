"""Real-time process settings, each applied when permitted, else one warning."""

from __future__ import annotations

import ctypes
import gc
import logging
import os

log = logging.getLogger("smofc.rt")

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_TIMERSLACK = 29


def apply_realtime(priority: int = 0, cpus: list[int] | None = None, lock_memory: bool = False,
                   timer_slack_ns: int | None = None, nice: int = 0) -> list[str]:
    """Apply what is asked; return one warning per setting that could not be applied."""
    warnings: list[str] = []
    if nice:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except OSError as exc:
            warnings.append(f"nice {nice} not applied: {exc.strerror}")
    libc = ctypes.CDLL(None, use_errno=True)
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except OSError as exc:
            warnings.append(f"CPU affinity {cpus} not applied: {exc.strerror}")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            warnings.append(f"SCHED_FIFO priority {priority} not applied: {exc.strerror}")
    if lock_memory:
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            warnings.append(f"mlockall not applied: {os.strerror(ctypes.get_errno())}")
    if timer_slack_ns is not None:
        if libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(max(timer_slack_ns, 1)), 0, 0, 0) != 0:
            warnings.append(f"timer slack {timer_slack_ns} ns not applied: {os.strerror(ctypes.get_errno())}")
    for w in warnings:
        log.warning(w)
    return warnings


def freeze_gc() -> None:
    """Move everything allocated at start out of the collector's way and stop automatic
    collections: a full collection costs milliseconds, more than a period."""
    gc.collect()
    gc.freeze()
    gc.disable()
