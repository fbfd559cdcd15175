"""The 500 Hz SYNC loop: the real-time shell around :class:`ControllerNode`.

Per tick k at deadline T_k (CLOCK_MONOTONIC, T_k = T_0 + k period, no drift):

* send SYNC(k); **read**: hand every frame to the node until it has DRIVE_ENCODER and
  DRIVE_CURRENT carrying k, or until T_k + collect_window_s;
* **update + write**: the node's VOLTAGE_CMD goes out at once, then its status frames
  and bookkeeping; CTRL_HEARTBEAT / CTRL_TIMING / CTRL_DIAG at 10 Hz;
* timing (wake-up, read, update, write, execution, period, SYNC -> command), the
  flight recorder of the last 64 ticks, one telemetry row.

After an overrun the loop does not burst: missed deadlines are counted and it waits for
the next one. Everything the loop decides (gates, supervision, the core) is the node's,
with no I/O of its own; this shell only sends, receives, keeps time and reports.

Frames move as raw (id, data) through :class:`smofc_common.frameio.FrameIO`: on the
local bus with no python-can Message per frame, on any other bus through python-can.
"""

from __future__ import annotations

import gc
import logging
import time

import can

from smofc_protocol.protocol import Codec, bus_counters
from smofc_common.frameio import FrameIO
from smofc_common.rtclock import sleep_until_ns
from smofc_common.sdnotify import Notifier
from smofc_common.timing import LoopTiming
from smofc_daemon.core.core import RECORD, record
from smofc_daemon.daemon.axes import Axes
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.events import EV_NONE
from smofc_daemon.daemon.node import CONSUMED, NAN, ControllerNode
from smofc_daemon.daemon.supervision import REASONS, RUNNING, SAFE_STOP, STATE_NAMES

log = logging.getLogger("smofc.daemon")

#: the flight recorder's length, ticks
FLIGHT = 64


class Daemon:
    """The real-time shell: ``run()`` until ``stop_requested``; ``node`` holds the logic."""

    def __init__(self, cfg: DaemonConfig, bus: can.BusABC, notifier: Notifier | None = None,
                 node: ControllerNode | None = None):
        self.cfg = cfg
        self.bus = bus
        self.io = FrameIO(bus)
        self.notifier = notifier or Notifier()
        #: the logic, one node per axis (cfg.axes); smofc identify hands in a node whose
        #: core runs its experiments
        self.nodes = [node] if node is not None else [ControllerNode(c, node=n) for n, c in cfg.axis_configs()]
        for nd in self.nodes:
            nd.on_transition = self._on_transition_of(nd)
        #: the first axis (the only one of a single-axis config)
        self.node = self.nodes[0]
        self.codec = self.node.codec
        #: every axis on the one SYNC (smofc_daemon.daemon.axes)
        self.axes = Axes(self.nodes, cfg.loop.stop_together)
        self.period_ns = int(round(cfg.core.period_s * 1e9))
        self.window_ns = int(cfg.loop.collect_window_s * 1e9)
        self.timing = LoopTiming()
        self.stop_requested = False
        self._ready_sent = False
        wd = self.notifier.watchdog_usec
        self._wd_interval_ns = wd * 500 if wd else 0  # half of WatchdogSec
        self._next_wd_ns = 0
        self._next_status_ns = 0
        self._next_gc_ns = 0
        #: telemetry ring (smofc_daemon.telemetry.ring.RingWriter) or None: one push per period
        self.telemetry = None
        self._telemetry_owner = None
        self.exec_ns = 0
        self._last_t0 = 0
        self.drained_at_start = 0
        # flight recorder: the last ticks, preallocated (no per-tick allocation)
        self._fr_k, self._fr_wake, self._fr_read, self._fr_have = (
            [0] * FLIGHT,
            [0.0] * FLIGHT,
            [0.0] * FLIGHT,
            [0] * FLIGHT,
        )
        self._fr_pos = 0
        self._fr_n = 0

    # what tests and tools read of the node, under the names they always had
    @property
    def state(self) -> int:
        return self.node.state

    @property
    def reason(self) -> int:
        return self.node.reason

    @property
    def counters(self):
        return self.node.counters

    @property
    def core(self):
        return self.node.core

    # ------------------------------------------------------------ reporting
    def _on_transition_of(self, nd: ControllerNode):
        def on_transition(old: int, state: int, reason: int) -> None:
            if state == SAFE_STOP:
                nd.log.warning("SAFE_STOP: %s (0 V, enable off); last ticks (k: wake us, read us, answers): %s",
                               REASONS[reason], self.flight_record())
            else:
                nd.log.info("%s -> %s", STATE_NAMES[old], STATE_NAMES[state])
            self.notifier.status(self.status_text())

        return on_transition

    @property
    def ticks(self) -> int:
        """Ticks run (the node's count of SYNCs: one fact, one counter)."""
        return self.node.counters.syncs

    def flight_record(self, n: int = 12) -> str:
        """The last ``n`` ticks from the flight recorder ring, oldest first."""
        out = []
        m = min(n, self._fr_n)
        for j in range(m):
            i = (self._fr_pos - m + j) % FLIGHT
            out.append(f"{self._fr_k[i]}: {self._fr_wake[i]:.0f}/{self._fr_read[i]:.0f}/{self._fr_have[i]}")
        return ", ".join(out)

    def status_text(self) -> str:
        if len(self.nodes) == 1:
            return self.node.status_text(self.timing.overruns)
        return "; ".join(f"axis {nd.node_id} {nd.status_text(self.timing.overruns)}" for nd in self.nodes)

    def stats(self) -> dict:
        """Everything counted (``--stats-json``): the first axis's at the top (a single-axis
        config's as always), every axis's under ``axes``, the transport's."""
        return {**self.node.stats(), "axes": [nd.stats() for nd in self.nodes],
                "other_frames": self.axes.other.counts()["codec_errors"], "drained_at_start": self.drained_at_start,
                "bus": {**bus_counters(self.bus), **self.io.counters()}}

    # ------------------------------------------------------------------ tick
    def tick(self, k: int, deadline_ns: int) -> None:
        """One tick of every axis (:class:`Axes`; one axis is the case N = 1): one SYNC; the
        window lasts until every axis has both samples; every axis's command goes out before
        any status frame."""
        axes, mono = self.axes, time.monotonic_ns
        send, recv = self.io.send, self.io.recv
        t0 = mono()
        a, d = axes.begin(k)
        send(a, d)
        t_sync = mono()
        # The window runs from the SYNC actually sent: after a late wake-up the drive
        # still gets its full window (the overrun logic, not the read, skips cycles).
        window_end = t_sync + self.window_ns
        spin = self.cfg.loop.spin_wait
        on_frame = axes.on_frame
        while True:
            left = window_end - mono()
            if left <= 0:
                break
            # Poll rather than sleep for the answers (spin_wait): they come within a
            # few hundred microseconds, and waking a sleeping process costs ~150 us here.
            fr = recv(0.0 if spin else left / 1e9)
            if fr is None:
                if spin:
                    continue
                break
            if on_frame(fr[1], fr[3], fr[2], mono()):
                break
        t_read = mono()
        for a, d in axes.end(k, t_read, self.io.lost):
            send(a, d)
        # the commands reached the bus this long after the tick's sample instant (the
        # drive samples on the SYNC grid: the deadline)
        t_cmd = mono()
        t_update = t_cmd
        for a, d in axes.after(k, (t_cmd - deadline_ns) / 1e9):
            send(a, d)
        t_write = mono()
        self._account(k, deadline_ns, t0, t_sync, t_read, t_cmd, t_update, t_write, 2 * axes.complete)

    def _account(self, k: int, deadline_ns: int, t0: int, t_sync: int, t_read: int, t_cmd: int, t_update: int,
                 t_write: int, have: int) -> None:
        """A tick's timing, flight record and telemetry row."""
        i = self._fr_pos
        self._fr_k[i], self._fr_wake[i], self._fr_read[i], self._fr_have[i] = (
            k, (t0 - deadline_ns) / 1e3, (t_read - t_sync) / 1e3, have)
        self._fr_pos = (i + 1) % FLIGHT
        self._fr_n += 1  #: entries written (the ring holds the last FLIGHT)
        tm = self.timing
        tm.wake.add((t0 - deadline_ns) / 1e3)
        tm.read.add((t_read - t_sync) / 1e3)
        tm.update.add((t_update - t_read) / 1e3)
        tm.write.add((t_write - t_update) / 1e3)
        tm.cmd.add((t_cmd - t_sync) / 1e3)
        self.exec_ns = (t_sync - t0) + (t_write - t_read)
        tm.exec.add(self.exec_ns / 1e3)
        if self._last_t0:
            tm.period.add((t0 - self._last_t0) / 1e3)  # wake to wake: the period as lived
        self._last_t0 = t0
        if self.telemetry is not None:
            self._push(k, (t0 - deadline_ns) / 1e3)
        if self._ready_sent is False and all(nd.state == RUNNING and nd.out is not None for nd in self.nodes):
            self.notifier.ready(self.status_text())
            self._ready_sent = True

    def attach_telemetry(self, telemetry) -> None:
        """``telemetry``: a :class:`smofc_daemon.telemetry.process.Telemetry`."""
        self._telemetry_owner = telemetry
        self.telemetry = telemetry.ring

    def _push(self, k: int, wake_us: float) -> None:
        """This tick into the telemetry ring, a record per axis: a few microseconds each,
        never blocks."""
        t = k * self.cfg.core.period_s
        wall = time.time()
        tm = self.timing
        exec_us = self.exec_ns / 1e3
        push = self.telemetry.push
        for node in self.nodes:
            state = node.state
            out = node.out
            if out is not None:
                push(k, t, wall, state, node.reason, *record(out), wake_us, exec_us, tm.overruns, node.event,
                     node.node_id)
            else:
                # no core output this tick: what the drive sent, the mode reported, 0 V
                vals = dict.fromkeys(RECORD, NAN)
                vals.update(w_meas=node.w_meas_rpm, i=node.i_meas, V=node.voltage,
                            mode=node.mode if state in (RUNNING, SAFE_STOP) else NAN)
                push(k, t, wall, state, node.reason, *(vals[n] for n in RECORD), wake_us, exec_us, tm.overruns,
                     node.event, node.node_id)
            node.event = EV_NONE

    def _push_skipped(self, k0: int, n: int) -> None:
        """Cycles skipped after an overrun: one row each per axis (no sample, no command), so
        the recording's timeline has every period and shows the gap."""
        wall = time.time()
        h = self.cfg.core.period_s
        gap = (NAN,) * len(RECORD)
        for j in range(min(n, 1000)):
            k = k0 + j
            for node in self.nodes:
                self.telemetry.push(k, k * h, wall, node.state, node.reason, *gap, NAN, NAN, self.timing.overruns,
                                    EV_NONE, node.node_id)

    def housekeeping(self, now_ns: int) -> None:
        """Heartbeat, timing report, systemd watchdog and status, the transport's upkeep
        (who joined the bus): after the tick's write, never inside it."""
        self.io.maintain()
        change = self.io.state_change()
        if change is not None:
            (log.info if change == "ok" else log.warning)("CAN bus: %s (%s)", change, self.io.counters())
        frames = self.axes.periodic(now_ns, self.timing)
        if frames:
            for a, d in frames:
                self.io.send(a, d)
            gc.collect(0)  # young generation only, once per heartbeat (automatic collection is off)
            if self._telemetry_owner is not None:
                self._telemetry_owner.check()
        if self._wd_interval_ns and now_ns >= self._next_wd_ns:
            self._next_wd_ns = now_ns + self._wd_interval_ns
            self.notifier.watchdog()
        if now_ns >= self._next_status_ns:
            self._next_status_ns = now_ns + 1_000_000_000
            self.notifier.status(self.status_text())
            if self.timing.overruns:
                self.node.throttle.warn("overrun", "%d overruns, %d missed cycles so far", self.timing.overruns,
                                        self.timing.missed_cycles)

    # ------------------------------------------------------------------- run
    def drain(self, limit: int = 100_000) -> int:
        """Drop what the bus queued for us before the first tick (the seconds between
        opening it and running: the telemetry's start, imports in a slow guest): those
        heartbeats are old, and judged as read they would not be."""
        n = 0
        while n < limit and self.io.recv(0.0) is not None:
            n += 1
        self.drained_at_start = n
        if n:
            log.info("dropped %d frames queued before the first tick", n)
        return n

    def run(self) -> int:
        self.drain()
        period = self.period_ns
        t_start = time.monotonic_ns() + period
        k = 0
        deadline = t_start
        early = int(self.cfg.loop.wake_early_s * 1e9)
        try:
            while not self.stop_requested:
                if early:
                    # Hybrid wait: the kernel wakes us `early` ahead, the last stretch is
                    # polled, so the tick starts on time on a core that is awake.
                    sleep_until_ns(deadline - early)
                    while time.monotonic_ns() < deadline:
                        pass
                else:
                    sleep_until_ns(deadline)
                self.tick(k, deadline)
                now = time.monotonic_ns()
                self.housekeeping(now)
                now = time.monotonic_ns()
                nxt = deadline + period
                if now > nxt:
                    # overrun: do not burst to catch up; skip to the next deadline ahead
                    missed = (now - deadline) // period
                    self.timing.overruns += 1
                    if self.exec_ns > period:
                        self.timing.overruns_exec += 1
                    self.timing.missed_cycles += int(missed)
                    if self.telemetry is not None:
                        self._push_skipped(k + 1, int(missed))
                    k += int(missed) + 1
                    deadline += (int(missed) + 1) * period
                else:
                    k += 1
                    deadline = nxt
        finally:
            self.safe_shutdown()
        return 0

    def safe_shutdown(self, k: int | None = None) -> None:
        """0 V with enable off, whatever happened; then say goodbye."""
        self.notifier.stopping()
        frames = [f for nd in self.nodes for f in nd.shutdown_frames(self.timing.overruns)]
        # every axis's 0 V first: a lost frame later in the list must not delay one
        frames.sort(key=lambda f: f[0] >= 0x700)
        for a, d in frames:
            try:
                self.io.send(a, d)
            except Exception:  # noqa: BLE001 - the bus may be gone; nothing else can be done
                pass
        log.info("stopped: last command 0 V, enable off; timing %s", _short(self.timing.summary()))


def can_filters(cfg: DaemonConfig) -> list[dict]:
    """The bus filters of every axis of ``cfg`` (what the loop consumes, nothing else)."""
    out: dict[int, dict] = {}
    for n, _c in cfg.axis_configs():
        for f in Codec(accept=CONSUMED, node=n).can_filters():
            out[f["can_id"]] = f
    return [out[i] for i in sorted(out)]


def _short(summary: dict) -> str:
    return ", ".join(f"{k} p99 {v['p99_us']:.0f} us" for k, v in summary.items() if isinstance(v, dict) and v["n"]) + \
        f", overruns {summary['overruns']}, missed {summary['missed_cycles']}"


__all__ = ["Daemon", "can_filters"]
