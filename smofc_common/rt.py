"""Real-time process settings (the ``realtime:`` section of both programs' configs), each
applied when permitted, else one warning."""

from __future__ import annotations

import ctypes
import gc
import logging
import os
from dataclasses import dataclass

from smofc_common.config import param

log = logging.getLogger("smofc.rt")

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_TIMERSLACK = 29
#: the kernel's default timer slack, ns
KERNEL_TIMER_SLACK_NS = 50_000


@dataclass
class RealtimeConfig:
    """``realtime:``, the same for the daemon and the drive."""

    # each program's config gives its own: the daemon 80, the drive 70, as the systemd
    # units (the loop above the drive it waits for); measured best on this 2-vCPU VM
    # beside a neighbour (docs: Performance)
    priority: int = param(0, "", "SCHED_FIFO priority, applied when permitted (0: normal scheduling)", min=0,
                          max=99)
    # another process's start-up burst must not starve the loop
    nice: int = param(-10, "", "CFS nice value under normal scheduling", min=-20, max=19)
    cpus: list[int] = param([], "", "CPU affinity (empty: all); pin the daemon and the drive apart when one polls")
    lock_memory: bool = param(False, doc="mlockall")
    timer_slack_ns: int = param(1000, "ns", "the process's timer slack (the kernel's default: 50000)",
                                min=1, max=10_000_000)

    def apply(self) -> list[str]:
        """Apply these settings to this process; one warning per setting not applied."""
        return apply_realtime(self.priority, self.cpus or None, self.lock_memory, self.timer_slack_ns, nice=self.nice)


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
