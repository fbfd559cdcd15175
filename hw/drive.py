"""The DS1104-like drive node: the plant in real time behind the CAN protocol.

Timing follows CANopen's synchronous model. The controller sends SYNC each period;
on each SYNC the drive advances the plant to now, samples encoder and current, and
answers with DRIVE_ENCODER, DRIVE_CURRENT (and DRIVE_TRUTH) carrying that SYNC's
counter. A VOLTAGE_CMD is applied the moment it arrives and held until the next.

Safety: no valid VOLTAGE_CMD for ``cmd_timeout`` -> 0 V at once and state WATCHDOG,
latched. The latch is released by a CTRL_COMMAND CLEAR, or by the controller sending
a command with ``enable = 0`` (it acknowledges that the drive is off); only then does
a command with ``enable = 1`` put voltage on the motor again. A controller that merely
resumes after a stall can therefore never re-energise the motor by itself. ESTOP is
released only by CLEAR.

:class:`DriveNode` is the logic with no I/O (frames and times in, frames out);
:func:`run` is the thin real-time shell around it.
"""

from __future__ import annotations

import gc
import logging
import signal
import time
from dataclasses import dataclass

import can

from hw.config import DriveConfig
from hw.faults import KIND_BY_CODE, FaultError, make_fault
from hw.drive_io import DriveIO
from hw.plant import PlantState
from hw.protocol import Assembler, Codec, bus_counters
from hw.sensors import wrap_signed
from smofc_common.sdnotify import Notifier
from smofc_common.timing import LoopTiming

log = logging.getLogger("smofc.drive")

DISABLED, ENABLED, WATCHDOG, ESTOP, FAULT = range(5)
STATE_NAMES = ("DISABLED", "ENABLED", "WATCHDOG", "ESTOP", "FAULT")

# error_flags bits (DRIVE_HEARTBEAT; also documented in the DBC)
F_CURRENT_LIMIT, F_VOLTAGE_SAT, F_BAD_FRAME, F_INJECT_REFUSED, F_NONFINITE, F_CMD_RANGE = (1 << k for k in range(6))

CONSUMED = {"SYNC", "VOLTAGE_CMD", "FAULT_INJECT", "CTRL_COMMAND"}
#: idle integration step of the real-time shell, s
IDLE_ADVANCE_S = 0.0005
#: how far behind now idle integration stays (frames in flight), s
IDLE_LAG_S = 0.001


@dataclass
class DriveCounters:
    syncs: int = 0
    commands: int = 0
    refused_inject: int = 0
    bad_params: int = 0
    stale_cmd: int = 0  #: VOLTAGE_CMDs whose counter was not the latest SYNC's
    refused_ctrl: int = 0  #: CTRL_COMMANDs refused (accept_remote_commands false)


class DriveNode:
    """Drive logic. Times are drive time in seconds (monotonic, from start)."""

    def __init__(self, cfg: DriveConfig):
        self.cfg = cfg
        self.codec = Codec(accept=CONSUMED)
        self.io = DriveIO(cfg)
        self.plant = self.io.plant
        self.faults = self.io.faults
        self.assembler = Assembler()
        self.state = DISABLED
        self.v_cmd = 0.0
        self.last_cmd_t: float | None = None
        self.watchdog_trips = 0
        self.counters = DriveCounters()
        self._flags_since_hb = 0
        self.next_heartbeat = 0.0
        self._cmd_kind = self.codec.choices("CTRL_COMMAND", "command")
        self.sync_counter: int | None = None  #: counter of the latest SYNC
        self._trip_logged = False

    # --------------------------------------------------------------- helpers
    @property
    def v_out(self) -> float:
        """Voltage commanded to the amplifier now, V (0 unless ENABLED)."""
        return self.v_cmd if self.state == ENABLED else 0.0

    def _advance(self, now: float) -> None:
        # Bus times can lie a sub-step behind the plant (frames read late): the plant
        # never goes back, the event takes effect at the plant's present.
        self.plant.advance_to(now, self.v_out)
        if not self.plant.finite:
            log.error("plant state is not finite; FAULT, 0 V, plant reset to rest")
            self.plant.state = PlantState(t=self.plant.state.t, temp=self.cfg.plant.thermal.T_amb)
            self.state = FAULT
            self.v_cmd = 0.0
            self._flags_since_hb |= F_NONFINITE

    def advance_idle(self, now: float) -> None:
        """Keep the plant near the present while waiting for frames, so that a SYNC
        finds little left to integrate and is answered sooner. The voltage is held
        until the next command anyway, so this changes nothing but when the work is
        done (a command in flight is applied a transit time later, as on a real bus)."""
        # Stop IDLE_LAG_S short of now: a command already on the bus but not yet read
        # (its bus time lies in that last stretch) must still find the plant before it,
        # or it would take effect late.
        if now - self.plant.state.t > IDLE_ADVANCE_S + IDLE_LAG_S:
            self._advance(now - IDLE_LAG_S)

    def next_deadline(self) -> float:
        """The next time :meth:`poll` has work: heartbeat or watchdog expiry."""
        t = self.next_heartbeat
        if self.state == ENABLED and self.last_cmd_t is not None:
            t = min(t, self.last_cmd_t + self.cfg.drive.cmd_timeout)
        return t

    # ---------------------------------------------------------------- input
    def handle(self, msg: can.Message, now: float) -> list[can.Message]:
        """React to one received frame; return the frames to send."""
        decoded = self.codec.decode(msg)
        if decoded is None:
            if msg.arbitration_id in self.codec.accept_ids:
                self._flags_since_hb |= F_BAD_FRAME
                if msg.arbitration_id == self.codec.ids["VOLTAGE_CMD"]:
                    self._flags_since_hb |= F_CMD_RANGE
            return []
        name, v = decoded
        if name == "SYNC":
            return self._on_sync(int(v["counter"]), now)
        if name == "VOLTAGE_CMD":
            self._on_command(v, now)
        elif name == "FAULT_INJECT":
            self._on_inject(v, now)
        elif name == "CTRL_COMMAND":
            self._on_ctrl_command(v, now)
        return []

    def _on_sync(self, counter: int, now: float) -> list[can.Message]:
        # The watchdog is judged at the SYNC's bus time: a command that was on the bus
        # before this SYNC has been handled already, however late this process reads.
        self.poll_watchdog(now)
        self._advance(now)
        self.counters.syncs += 1
        self.sync_counter = counter
        sm = self.io.sample()
        c = self.codec
        out = [
            c.encode("DRIVE_ENCODER", strict=False, position=wrap_signed(sm.count, 24), speed_meas=_clip(sm.speed_meas, 83886.0),
                     counter=counter),
            c.encode(
                "DRIVE_CURRENT",
                strict=False,
                current=_clip(sm.current, 52.0),
                voltage_applied=_clip(sm.voltage_applied, 524.0),
                counter=counter,
                current_limited=int(sm.current_limited),
                voltage_saturated=int(sm.voltage_saturated),
            ),
        ]
        if sm.current_limited:
            self._flags_since_hb |= F_CURRENT_LIMIT
        if sm.voltage_saturated:
            self._flags_since_hb |= F_VOLTAGE_SAT
        if self.cfg.drive.send_truth:
            out.append(
                c.encode(
                    "DRIVE_TRUTH",
                    strict=False,
                    speed_true=_clip(sm.speed_true, 214748.0),
                    counter=counter,
                    load_torque=_clip(sm.load_torque, 3.2767),
                )
            )
        return out

    def _on_command(self, v: dict, now: float) -> None:
        if int(v["counter"]) != self.sync_counter:
            # Not this cycle's: a late or foreign frame (CAN does not say who sent it).
            # Ignored, and it does not feed the watchdog: only the timing master's answer
            # to the current SYNC keeps the motor energised.
            self.counters.stale_cmd += 1
            return
        # The old voltage held up to this instant; the new one from now on.
        self._advance(now)
        self.counters.commands += 1
        self.last_cmd_t = now
        enable = int(v["enable"])
        if self.state in (ESTOP, FAULT):
            return
        if self.state == WATCHDOG:
            if not enable:
                log.info("watchdog latch acknowledged by a command with enable = 0")
                self.state = DISABLED
            return
        if enable:
            if self.state != ENABLED:
                log.info("enabled")
            self.state, self.v_cmd = ENABLED, float(v["voltage"])
        else:
            self.state, self.v_cmd = DISABLED, 0.0

    def _on_inject(self, v: dict, now: float) -> None:
        done = self.assembler.feed(v)
        if done is None:
            return
        header, params = done
        if not self.cfg.drive.allow_fault_injection:
            self.counters.refused_inject += 1
            self._flags_since_hb |= F_INJECT_REFUSED
            log.warning("FAULT_INJECT refused: allow_fault_injection is false (%d refused)", self.counters.refused_inject)
            return
        kind = KIND_BY_CODE[int(header["kind"])]
        try:
            spec = make_fault(kind, params, start=now + float(header["delay"]))
        except FaultError as exc:
            self.counters.bad_params += 1
            self._flags_since_hb |= F_BAD_FRAME
            log.warning("FAULT_INJECT ignored: %s", exc)
            return
        self._advance(now)
        self.faults.schedule(spec)
        log.info("fault %s %s scheduled at t = %.3f s", spec.kind, spec.params, spec.start)

    def _on_ctrl_command(self, v: dict, now: float) -> None:
        if int(v["target"]) not in (0, 2):  # ALL or DRIVE
            return
        cmd = self._cmd_kind.get(int(v["command"]))
        if not self.cfg.drive.accept_remote_commands:
            self.counters.refused_ctrl += 1
            log.warning("CTRL_COMMAND %s refused: accept_remote_commands is false (%d refused)", cmd,
                        self.counters.refused_ctrl)
            return
        self._advance(now)
        if cmd == "ESTOP":
            log.warning("ESTOP: 0 V, latched until CLEAR")
            self.state, self.v_cmd = ESTOP, 0.0
        elif cmd == "CLEAR" and self.state in (WATCHDOG, ESTOP, FAULT):
            log.info("CLEAR: %s released", STATE_NAMES[self.state])
            self.state, self.v_cmd = DISABLED, 0.0

    # ------------------------------------------------------------- periodic
    def poll_watchdog(self, now: float) -> None:
        if self.state != ENABLED or self.last_cmd_t is None:
            return
        expiry = self.last_cmd_t + self.cfg.drive.cmd_timeout
        if now >= expiry:
            # Integrate with the old voltage up to the expiry, then 0 V.
            self._advance(expiry)
            self.state, self.v_cmd = WATCHDOG, 0.0
            self.watchdog_trips += 1
            log.warning("watchdog: no VOLTAGE_CMD for %.0f ms -> 0 V, latched (trip %d)",
                        self.cfg.drive.cmd_timeout * 1e3, self.watchdog_trips)

    def poll(self, now: float) -> list[can.Message]:
        """Timed work (watchdog, heartbeat); return frames to send."""
        self.poll_watchdog(now)
        if now < self.next_heartbeat:
            return []
        self.next_heartbeat = max(self.next_heartbeat + self.cfg.drive.heartbeat_period, now)
        return self.heartbeat(now)

    def heartbeat(self, now: float) -> list[can.Message]:
        flags = self._flags_since_hb | (F_NONFINITE if self.state == FAULT else 0)
        self._flags_since_hb = 0
        e = self.codec.errors
        c = self.codec
        m16 = 0xFFFF
        return [
            c.encode(
                "DRIVE_HEARTBEAT",
                state=self.state,
                error_flags=flags,
                watchdog_trips=self.watchdog_trips & m16,
                fault_kind=self.faults.kind_code,
                uptime=min(now, 167772.0),
            ),
            c.encode(
                "DRIVE_DIAG",
                bad_length=e["bad_length"] & m16,
                bad_value=(e["bad_value"] + self.counters.bad_params + self.assembler.orphans) & m16,
                unknown_kind=(e["unknown_kind"] + e["bad_mux"]) & m16,
                refused_inject=self.counters.refused_inject & m16,
            ),
            c.encode("DRIVE_DIAG2", stale_cmd=self.counters.stale_cmd & m16,
                     refused_ctrl=self.counters.refused_ctrl & m16),
        ]

    def stats(self) -> dict:
        """Everything counted, for ``--stats-json`` (tests and the soak read it)."""
        from dataclasses import asdict

        return {"counters": asdict(self.counters), **self.codec.counts(), "assembler_orphans": self.assembler.orphans,
                "watchdog_trips": self.watchdog_trips, "state": STATE_NAMES[self.state]}

    def safe_stop(self, now: float) -> None:
        self._advance(now)
        self.state, self.v_cmd = DISABLED, 0.0


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def open_bus(can_kwargs: dict) -> can.BusABC:
    return can.Bus(**can_kwargs)


def run(cfg: DriveConfig, bus: can.BusABC | None = None, stats_json: str | None = None) -> int:
    """Serve the protocol until SIGTERM/SIGINT. Returns the exit code."""
    from smofc_common.rt import apply_realtime, freeze_gc

    stop = False

    def _stop(signum, _frame):
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    own_bus = bus is None
    node = DriveNode(cfg)
    bus = bus or open_bus({"can_filters": node.codec.can_filters(), **cfg.can})
    apply_realtime(cfg.drive.realtime_priority, cfg.drive.cpus or None, nice=cfg.drive.nice)
    freeze_gc()
    t0 = time.monotonic()

    def bus_time(msg: can.Message) -> float:
        """Drive time at which ``msg`` entered the bus (its timestamp), else now."""
        now = time.monotonic() - t0
        age = time.time() - msg.timestamp
        return now - age if 0.0 <= age < 1.0 else now

    latency = LoopTiming()
    sync_id = node.codec.ids["SYNC"]
    cmd_id = node.codec.ids["VOLTAGE_CMD"]
    awaiting_cmd = False
    spin = cfg.drive.spin_us * 1e-6
    last_sync: float | None = None
    sync_period = 0.002
    log.info("drive up on %s (injection %s)", bus.channel_info,
             "allowed" if cfg.drive.allow_fault_injection else "refused")
    for f in node.heartbeat(0.0):
        bus.send(f)
    notifier = Notifier()
    notifier.ready("drive up")
    wd_every = notifier.watchdog_usec / 2e6 if notifier.watchdog_usec else 0.0
    next_wd = 0.0
    try:
        while not stop:
            now = time.monotonic() - t0
            wait = min(node.next_deadline() - now, IDLE_ADVANCE_S)
            if spin > 0 and last_sync is not None:
                # Busy-poll from `spin` before the SYNC we expect until that cycle's
                # VOLTAGE_CMD is in (or a period later). On this VM a frame sent to a
                # sleeping process costs its sender 60-300 us (the wake-up), and the
                # sleeper answers ~130 us late; a polling receiver costs neither. Costs
                # (spin + SYNC->command time) / period of a core: pin the drive and the
                # daemon to different CPUs.
                expected = last_sync + sync_period
                if awaiting_cmd and now <= last_sync + sync_period:
                    wait = 0.0
                elif expected - spin <= now <= expected + sync_period:
                    wait = 0.0
                else:
                    wait = min(wait, max(expected - spin - now, 0.0))
            msg = bus.recv(timeout=max(wait, 0.0))
            # Drain what is queued before judging the watchdog: a stall of this process
            # must not look like a silent controller.
            drained = 0
            while msg is not None:
                age_in = time.time() - msg.timestamp
                for f in node.handle(msg, bus_time(msg)):
                    bus.send(f)
                if msg.arbitration_id == cmd_id:
                    awaiting_cmd = False
                elif msg.arbitration_id == sync_id:
                    awaiting_cmd = True
                    latency.read.add(age_in * 1e6)  # SYNC on the bus -> read by us
                    latency.exec.add((time.time() - msg.timestamp - age_in) * 1e6)  # -> answers sent
                    t_sync = bus_time(msg)
                    if last_sync is not None and 0.0 < t_sync - last_sync < 0.1:
                        sync_period += 0.05 * (t_sync - last_sync - sync_period)
                    last_sync = t_sync
                drained += 1
                # bounded, so that a flood cannot starve the heartbeat and the watchdog
                msg = bus.recv(timeout=0.0) if drained < 256 else None
            now = time.monotonic() - t0
            node.advance_idle(now)
            hb_due = now >= node.next_heartbeat
            out = node.poll(now)
            if hb_due:
                gc.collect(0)  # young generation only: tens of microseconds, once per heartbeat
            if wd_every and now >= next_wd:
                next_wd = now + wd_every
                notifier.watchdog()  # from the loop itself: a stalled drive gets restarted
            for f in out:
                bus.send(f)
    finally:
        node.safe_stop(time.monotonic() - t0)
        try:
            for f in node.heartbeat(time.monotonic() - t0):
                bus.send(f)
        except Exception:  # noqa: BLE001 - the bus may already be gone; 0 V is set anyway
            pass
        if own_bus:
            bus.shutdown()
        log.info("drive stopped at 0 V; SYNC read latency %s, answer time %s", latency.read.summary(),
                 latency.exec.summary())
        if stats_json:
            import json

            with open(stats_json, "w") as f:
                json.dump({**node.stats(), "bus": bus_counters(bus)}, f, indent=2)
    return 0

