"""The drive's real-time shell: frames from the bus into ``DriveNode``, its answers out.

The same shape as the controller's (``smofc_daemon/daemon/loop.py`` ``Daemon``): the logic
is the node (``hw/drive.py``, no I/O), the shell owns the waiting, the bus and the service
manager; ``run()`` serves until ``stop_requested`` and always ends at 0 V. ``smofc drive``
(``hw/drive_cli.py``) opens the bus, sets the signals and the real-time settings.
"""

from __future__ import annotations

import gc
import logging
import os
import time
from typing import Any

import can

from hw.config import DriveConfig
from hw.drive import MAX_SLEEP_S, DriveNode
from smofc_common.frameio import Frame, FrameIO
from smofc_common.sdnotify import Notifier
from smofc_common.timing import LoopTiming
from smofc_protocol.protocol import bus_counters

log = logging.getLogger("smofc.drive")

#: frames handled in one turn at most: a flood cannot starve the heartbeat and the watchdog
DRAIN_MAX = 256


class DriveShell:
    """Serve the protocol on ``bus`` until ``stop_requested``; ``node`` holds the logic."""

    def __init__(self, cfg: DriveConfig, bus: can.BusABC, notifier: Notifier | None = None,
                 node: DriveNode | None = None):
        self.cfg = cfg
        self.bus = bus
        self.node = node or DriveNode(cfg)
        self.io = FrameIO(bus)
        self.notifier = notifier or Notifier()
        self.stop_requested = False
        #: SYNC on the bus -> read by us (read), -> answers sent (exec), us
        self.latency = LoopTiming()
        self.wakeups = 0  #: turns of the loop: frames and deadlines (what the drive's CPU goes on)
        self._sync_id = self.node.codec.ids["SYNC"]
        self._yield = os.sched_yield if cfg.drive.yield_after_answers else None
        self._spin = cfg.drive.spin_us * 1e-6
        wd = self.notifier.watchdog_usec
        self._wd_every = wd / 2e6 if wd else 0.0  # half of WatchdogSec, s
        self._next_wd = 0.0
        self._t0 = time.monotonic()  # run() starts the clock again
        self._pending: Frame | None = None  #: a frame read by the last look before judging the watchdog

    def now(self) -> float:
        """Drive time: s since the shell started (CLOCK_MONOTONIC)."""
        return time.monotonic() - self._t0

    # ------------------------------------------------------------------- run
    def run(self) -> int:
        node, send = self.node, self.io.send
        self._t0 = time.monotonic()
        log.info("drive up on %s (injection %s)", self.bus.channel_info,
                 "allowed" if self.cfg.drive.allow_fault_injection else "refused")
        for a, d in node.heartbeat(0.0):
            send(a, d)
        self.notifier.ready("drive up")
        try:
            while not self.stop_requested:
                self.wakeups += 1
                now = self.serve(self._wait())
                if now is not None:
                    self.housekeeping(now)
        finally:
            self.safe_shutdown()
        return 0

    def _wait(self) -> float:
        """How long the next read may block, s."""
        node, now = self.node, self.now()
        wait = min(node.next_deadline() - now, MAX_SLEEP_S)
        if self._spin > 0:
            # Busy-poll from `spin` before the SYNC we expect until that cycle's
            # VOLTAGE_CMD is in. A frame sent to a polling process costs its sender no
            # wake-up; costs (spin + SYNC->command time) / period of a core: pin the
            # drive and the daemon to different CPUs.
            t_sync = node.sync_clock.next_sync()
            if not node.command_in and node.sync_counter is not None:
                wait = 0.0
            elif t_sync is not None:
                wait = 0.0 if now >= t_sync - self._spin else min(wait, t_sync - self._spin - now)
        return wait if wait > 0.0 else 0.0

    def serve(self, wait: float) -> float | None:
        """Read for up to ``wait`` s and handle what is queued. Returns the drive time up to
        which every frame has been read (housekeeping may judge the watchdog there), or
        None if one more frame came in after the clock was read (serve it first)."""
        node, io, mono, wall = self.node, self.io, time.monotonic, time.time
        recv, send_many, t0 = io.recv, io.send_many, self._t0
        fr = self._pending if self._pending is not None else recv(wait)
        self._pending = None
        # Drain what is queued before judging the watchdog: a stall of this process
        # must not look like a silent controller.
        drained = 0
        while fr is not None:
            ts, arb, flags, data = fr
            # the frame's bus time in drive time (bus stamps are CLOCK_REALTIME)
            t_read = wall()
            age = t_read - ts
            now = mono() - t0
            t_bus = now - age if 0.0 <= age < 1.0 else now
            out = node.handle_frame(arb, data, flags, t_bus)
            if out:
                # the SYNC's answers, handed over at once: the controller is woken
                # once for both (on a shared CPU it would run between two sends)
                send_many(out)
                t_sent = wall()
                # The answers woke the controller; if it shares this CPU, let it run
                # now rather than after our bookkeeping (on its own CPU: a no-op call)
                if self._yield is not None:
                    self._yield()
                if arb == self._sync_id:
                    self.latency.read.add(age * 1e6)
                    self.latency.exec.add((t_sent - ts) * 1e6)
            node.finish_sync()
            drained += 1
            fr = recv(0.0) if drained < DRAIN_MAX else None
        now = mono() - t0
        if drained < DRAIN_MAX:
            # The clock first, then one more look: a wait that timed out while this
            # process was stopped returns nothing with the stall's frames queued, and
            # the watchdog must not be judged at `now` before they are read at their
            # bus times (tests/test_supervision_process.py stops the drive to check).
            self._pending = recv(0.0)
            if self._pending is not None:
                return None
        return now

    def housekeeping(self, now: float) -> None:
        """Between frames: the watchdog and the plant up to ``now``, the bus's state, the
        heartbeat, the service manager's watchdog."""
        node, io = self.node, self.io
        node.advance_idle(now)
        io.maintain()  # who joined the bus: between frames, never inside an answer
        change = io.state_change()
        if change is not None:
            # the drive needs no cause of its own: without commands its watchdog acts
            (log.info if change == "ok" else log.warning)("CAN bus: %s (%s)", change, io.counters())
        hb_due = now >= node.next_heartbeat
        out = node.poll(now)
        if hb_due:
            gc.collect(0)  # young generation only: tens of microseconds, once per heartbeat
        if self._wd_every and now >= self._next_wd:
            self._next_wd = now + self._wd_every
            self.notifier.watchdog()  # from the loop itself: a stalled drive gets restarted
        for a, d in out:
            io.send(a, d)

    def safe_shutdown(self) -> None:
        """0 V, whatever happened; then a last heartbeat."""
        self.node.safe_stop(self.now())
        try:
            for a, d in self.node.heartbeat(self.now()):
                self.io.send(a, d)
        except Exception:  # noqa: BLE001 - the bus may already be gone; 0 V is set anyway
            pass
        log.info("drive stopped at 0 V; SYNC read latency %s, answer time %s", self.latency.read.summary(),
                 self.latency.exec.summary())

    def stats(self) -> dict[str, Any]:
        """Everything counted (``--stats-json``): the node's, the transport's, the timing."""
        return {**self.node.stats(), "bus": {**bus_counters(self.bus), **self.io.counters()},
                "timing": {"sync_read": self.latency.read.summary(), "sync_to_answers": self.latency.exec.summary(),
                           "wakeups": self.wakeups, "run_s": round(self.now(), 3)}}
