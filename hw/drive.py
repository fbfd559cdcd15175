"""The DS1104-like drive node: the plant in real time behind the CAN protocol.

Timing follows CANopen's synchronous model. The controller sends SYNC each period;
on each SYNC the drive advances the plant to the SYNC's bus time, samples encoder and
current, and answers with DRIVE_ENCODER, DRIVE_CURRENT (then DRIVE_TRUTH) carrying that
SYNC's counter. A VOLTAGE_CMD is applied the moment it arrives and held until the next.

Sampling is phase-locked to the SYNC grid, as a DS1104's I/O latched by its own 500 Hz
timer (or a CANopen drive that locks its cycle to SYNC): :class:`hw.sync_clock.SyncClock`
learns from the SYNCs seen when the next one is due (the master's deadline, the earliest
it ever comes), and the drive latches its sensors at that instant. Once the cycle's
command is in, the voltage is known until the next SYNC's command, so the drive then
integrates the plant up to the instant, samples and encodes the answers (in the
command's own wake-up: ``presync_us`` 2000 at 500 Hz; a smaller value defers it to a
timer wake-up of its own, which costs more than it buys, docs: Performance); the SYNC
itself only puts its counter in and sends them. Until the clock is
locked (the first SYNCs, a new master), after an overrun of the master (a SYNC more than
a period after the latch) and whenever the latch could not be taken, the drive samples
at the SYNC's bus time instead. Frames of other kinds (ESTOP, CLEAR, FAULT_INJECT) act at
their bus time, or at the plant's present if that is later: at most ``presync_us`` late,
between a command and the next latch (a real drive acts at its next interrupt).

Safety: no valid VOLTAGE_CMD for ``cmd_timeout_s`` -> 0 V at once and state WATCHDOG,
latched. The latch is released by a CTRL_COMMAND CLEAR, or by the controller sending
a command with ``enable = 0`` (it acknowledges that the drive is off); only then does
a command with ``enable = 1`` put voltage on the motor again. A controller that merely
resumes after a stall can therefore never re-energise the motor by itself. ESTOP is
released only by CLEAR.

:class:`DriveNode` is the logic with no I/O (frames and times in, frames out);
``hw/drive_shell.py`` ``DriveShell`` is the real-time shell around it.
"""

from __future__ import annotations

import logging
from typing import Any
from dataclasses import dataclass

import can

from hw.config import DriveConfig
from hw.faults import KIND_BY_CODE, FaultError, make_fault
from hw.drive_io import DriveIO
from hw.plant import PlantState
from smofc_protocol.protocol import Assembler, Codec, choice_names, enum_codes, flag_masks
from hw.sensors import wrap_signed
from hw.sync_clock import SyncClock
from smofc_common.frameio import message_flags

log = logging.getLogger("smofc.drive")

# codes from the DBC's value table of DRIVE_HEARTBEAT.state, named here
STATE_NAMES = choice_names("DRIVE_HEARTBEAT", "state")
DISABLED, ENABLED, WATCHDOG, ESTOP, FAULT = enum_codes("DRIVE_HEARTBEAT", "state", "DISABLED", "ENABLED", "WATCHDOG",
                                                       "ESTOP", "FAULT")

# error_flags bits, from DRIVE_HEARTBEAT.error_flags's comment in the DBC, named here
F_CURRENT_LIMIT, F_VOLTAGE_SAT, F_BAD_FRAME, F_INJECT_REFUSED, F_NONFINITE, F_CMD_RANGE = flag_masks(
    "DRIVE_HEARTBEAT", "error_flags", "current limit active", "voltage saturated", "bad frame seen",
    "injection refused", "plant state non-finite", "command out of range")

#: an answer frame before its counter is put in: (id, payload as an int, the counter's bit, length)
AnswerFrame = tuple[int, int, int, int]

CONSUMED = {"SYNC", "VOLTAGE_CMD", "FAULT_INJECT", "CTRL_COMMAND"}
#: longest sleep of the shell (the SYNC itself wakes it), s
MAX_SLEEP_S = 0.05


@dataclass
class DriveCounters:
    syncs: int = 0
    commands: int = 0
    refused_inject: int = 0
    bad_params: int = 0
    stale_cmd: int = 0  #: VOLTAGE_CMDs whose counter was not the latest SYNC's
    refused_ctrl: int = 0  #: CTRL_COMMANDs refused (accept_remote_commands false)
    latched: int = 0  #: SYNCs answered with the sample latched on the SYNC grid
    early_syncs: int = 0  #: of those, SYNCs that came more than a sub-step before the latch instant
    stale_latches: int = 0  #: latches not used: the SYNC came more than a period after (master overran)
    #: a second VOLTAGE_CMD for one SYNC: two controllers on this node ID (the second is not applied)
    duplicate_cmd: int = 0


class DriveNode:
    """Drive logic. Times are drive time in seconds (monotonic, from start)."""

    def __init__(self, cfg: DriveConfig):
        self.cfg = cfg
        self.codec = Codec(accept=CONSUMED, node=cfg.drive.node)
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
        self._cmd_counter: int | None = None  #: counter of the latest applied command
        self._trip_logged = False
        self.sync_clock = SyncClock()
        self._presync = cfg.drive.presync_us * 1e-6
        #: how far behind now idle integration stays while the cycle's command is awaited (it
        #: is in flight: it must still find the plant before its bus time), and how often it
        #: wakes meanwhile, s
        self._idle_step = cfg.drive.idle_step_us * 1e-6
        #: the latched sample for the next SYNC: (instant, [(id, payload with counter 0 as
        #: int, counter's bit position, length)], sample flags) or None
        self._latch: tuple[float, list[AnswerFrame], int] | None = None
        #: a SYNC answered from the latch, its bookkeeping not yet done: (counter, bus time, the latch)
        self._sync_pending: tuple[int, float, tuple[float, list[AnswerFrame], int]] | None = None
        self.last_sample_t: float | None = None  #: plant time of the last sample sent, s
        ids = self.codec.ids
        self._id_sync, self._id_cmd = ids["SYNC"], ids["VOLTAGE_CMD"]
        self._id_enc, self._id_cur, self._id_truth = ids["DRIVE_ENCODER"], ids["DRIVE_CURRENT"], ids["DRIVE_TRUTH"]
        lay = self.codec.layouts
        self._pack_enc, self._pack_cur = lay["DRIVE_ENCODER"].encode, lay["DRIVE_CURRENT"].encode
        self._pack_truth = lay["DRIVE_TRUTH"].encode
        self._decode_sync = lay["SYNC"].decode
        self._counter_bit = {name: next(sg.start for sg in lay[name].signals if sg.name == "counter")
                             for name in ("DRIVE_ENCODER", "DRIVE_CURRENT", "DRIVE_TRUTH")}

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

    @property
    def command_in(self) -> bool:
        """Has the latest SYNC's command been applied (the voltage is known until the next)?"""
        return self.sync_counter is not None and self._cmd_counter == self.sync_counter

    def _expiry(self) -> float | None:
        if self.state == ENABLED and self.last_cmd_t is not None:
            return self.last_cmd_t + self.cfg.drive.cmd_timeout_s
        return None

    def advance_idle(self, now: float) -> None:
        """Integrate while waiting for frames, so that a SYNC finds little left to do; the
        voltage is held until the next command anyway, this changes only when the work
        is done. Waiting for the cycle's command, stay ``idle_step_us`` behind now (the
        command may be on the bus, not yet read: it must find the plant before its bus
        time); with it in, follow now; from ``presync_us`` before the next SYNC is due,
        integrate up to that instant and latch the sample. Never past a watchdog expiry."""
        self.finish_sync()
        expiry = self._expiry()
        cmd_in = self.command_in
        target = now if cmd_in else now - self._idle_step
        if expiry is not None and target > expiry:
            target = expiry
        if target - self.plant.state.t >= self.plant.h:
            self._advance(target)
        if cmd_in and self._latch is None:
            t_latch = self.sync_clock.next_sync()
            if (t_latch is not None and now >= t_latch - self._presync and t_latch >= self.plant.state.t
                    and (expiry is None or t_latch <= expiry)):
                self._advance(t_latch)
                self._latch = (t_latch, *self._sample_frames(0))

    def next_deadline(self) -> float:
        """The next time the shell must wake without a frame: heartbeat, watchdog
        expiry, the latch before the next SYNC, or (awaiting the cycle's command) the
        lagging integration's next step (idle_step_us)."""
        self.finish_sync()
        t = self.next_heartbeat
        expiry = self._expiry()
        if expiry is not None:
            t = min(t, expiry)
        if not self.command_in:
            return min(t, self.plant.state.t + self._idle_step + self._idle_step)
        if self._latch is None:
            t_latch = self.sync_clock.next_sync()
            if t_latch is not None:
                t = min(t, t_latch - self._presync)
        return t

    # ---------------------------------------------------------------- input
    def handle(self, msg: can.Message, now: float) -> list[can.Message]:
        """:meth:`handle_frame` for a python-can Message (tools, tests), bookkeeping included."""
        out = self.handle_frame(msg.arbitration_id, bytes(msg.data), message_flags(msg), now)
        self.finish_sync()
        return [can.Message(arbitration_id=a, data=d, is_extended_id=False) for a, d in out]

    def handle_frame(self, arbitration_id: int, data: bytes, flags: int, now: float) -> list[tuple[int, bytes]]:
        """React to one received frame at drive time ``now``; return the frames to send
        as (arbitration id, data), the SYNC's answers first."""
        if self._sync_pending is not None:
            self.finish_sync()
        if arbitration_id == self._id_sync and not flags:
            v = self._decode_sync(data)
            if v.__class__ is dict:  # the hot path: one frame a period
                self.codec.decoded["SYNC"] += 1
                return self._on_sync(v["counter"], now)
        decoded = self.codec.decode_frame(arbitration_id, data, flags)
        if decoded is None:
            if arbitration_id in self.codec.accept_ids:
                self._flags_since_hb |= F_BAD_FRAME
                if arbitration_id == self._id_cmd:
                    self._flags_since_hb |= F_CMD_RANGE
            return []
        name, v = decoded
        if name == "VOLTAGE_CMD":
            self._on_command(v, now)
        elif name == "FAULT_INJECT":
            self._on_inject(v, now)
        elif name == "CTRL_COMMAND":
            self._on_ctrl_command(v, now)
        return []

    def _sample_frames(self, counter: int) -> tuple[list[AnswerFrame], int]:
        """Sample the sensors at the plant's present: the answer frames (payload as an
        int, to take the counter later) and the heartbeat flags the sample raises."""
        sm = self.io.sample()
        self.last_sample_t = sm.t
        bits = self._counter_bit
        out = [
            (self._id_enc, int.from_bytes(self._pack_enc(position=wrap_signed(sm.count, 24), speed_meas=sm.speed_meas,
                                                         counter=counter), "little"), bits["DRIVE_ENCODER"], 8),
            (self._id_cur, int.from_bytes(self._pack_cur(current=sm.current, voltage_applied=sm.voltage_applied,
                                                         counter=counter, current_limited=int(sm.current_limited),
                                                         voltage_saturated=int(sm.voltage_saturated)), "little"),
             bits["DRIVE_CURRENT"], 8),
        ]
        if self.cfg.drive.send_truth:
            out.append((self._id_truth, int.from_bytes(self._pack_truth(speed_true=sm.speed_true, counter=counter,
                                                                        load_torque=sm.load_torque), "little"),
                        bits["DRIVE_TRUTH"], 8))
        flags = (F_CURRENT_LIMIT if sm.current_limited else 0) | (F_VOLTAGE_SAT if sm.voltage_saturated else 0)
        return out, flags

    def _on_sync(self, counter: int, now: float) -> list[tuple[int, bytes]]:
        latch, self._latch = self._latch, None
        period = self.sync_clock.period
        if latch is not None and period is not None and now < latch[0] + period:
            # The sample was latched on the grid while we waited: counter in, send. The
            # rest waits until the answers are out (finish_sync): none of it changes them
            # (the latch lies before any watchdog expiry).
            self._sync_pending = (counter, now, latch)
            return [(a, (base | (counter << bit)).to_bytes(n, "little")) for a, base, bit, n in latch[1]]
        # The watchdog is judged at the SYNC's bus time: a command that was on the bus
        # before this SYNC has been handled already, however late this process reads.
        self.poll_watchdog(now)
        if latch is not None:
            self.counters.stale_latches += 1
        self._advance(now)
        frames, sflags = self._sample_frames(counter)
        self._sync_done(counter, now, sflags)
        return [(a, base.to_bytes(n, "little")) for a, base, _bit, n in frames]

    def finish_sync(self) -> None:
        """The bookkeeping of a SYNC answered from the latch, after its answers are sent;
        every other entry point calls it first, so it is never skipped."""
        pending = self._sync_pending
        if pending is None:
            return
        self._sync_pending = None
        counter, now, latch = pending
        self.poll_watchdog(now)
        c = self.counters
        c.latched += 1
        if now < latch[0] - self.plant.h:  # more than a sub-step: the sample lies after the SYNC
            c.early_syncs += 1
        self._sync_done(counter, now, latch[2])

    def _sync_done(self, counter: int, now: float, sflags: int) -> None:
        self.counters.syncs += 1
        self.sync_counter = counter
        self._flags_since_hb |= sflags
        self.sync_clock.observe(counter, now)

    def _on_command(self, v: dict[str, Any], now: float) -> None:
        if int(v["enable"]) and self._cmd_counter is not None and int(v["counter"]) == self._cmd_counter \
                == self.sync_counter:
            # One SYNC, one command: a second one with the cycle's counter is a second
            # controller speaking as our node. Counted (DRIVE_DIAG2) and not applied (a
            # second 0 V with enable off is: a controller's goodbye sends it twice).
            self.counters.duplicate_cmd += 1
            return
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
        self._cmd_counter = self.sync_counter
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

    def _on_inject(self, v: dict[str, Any], now: float) -> None:
        done = self.assembler.feed(v)
        if done is None:
            return
        header, params = done
        if not self.cfg.drive.allow_fault_injection:
            self.counters.refused_inject += 1
            self._flags_since_hb |= F_INJECT_REFUSED
            log.warning(
                "FAULT_INJECT refused: allow_fault_injection is false (%d refused)", self.counters.refused_inject
            )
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

    def _on_ctrl_command(self, v: dict[str, Any], now: float) -> None:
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
        expiry = self.last_cmd_t + self.cfg.drive.cmd_timeout_s
        if now >= expiry:
            # Integrate with the old voltage up to the expiry, then 0 V.
            self._advance(expiry)
            self.state, self.v_cmd = WATCHDOG, 0.0
            self.watchdog_trips += 1
            log.warning("watchdog: no VOLTAGE_CMD for %.0f ms -> 0 V, latched (trip %d)",
                        self.cfg.drive.cmd_timeout_s * 1e3, self.watchdog_trips)

    def poll(self, now: float) -> list[tuple[int, bytes]]:
        """Timed work (watchdog, heartbeat); return frames to send."""
        self.finish_sync()
        self.poll_watchdog(now)
        if now < self.next_heartbeat:
            return []
        self.next_heartbeat = max(self.next_heartbeat + self.cfg.drive.heartbeat_period_s, now)
        return self.heartbeat(now)

    def heartbeat(self, now: float) -> list[tuple[int, bytes]]:
        self.finish_sync()
        flags = self._flags_since_hb | (F_NONFINITE if self.state == FAULT else 0)
        self._flags_since_hb = 0
        e = self.codec.errors
        c = self.codec
        m16 = 0xFFFF
        return [
            (c.ids["DRIVE_HEARTBEAT"], c.pack(
                "DRIVE_HEARTBEAT",
                state=self.state,
                error_flags=flags,
                watchdog_trips=self.watchdog_trips & 0xFFF,  # 12 bits on the wire: wraps
                fault_kind=self.faults.kind_code,
                uptime=now,  # saturates at the DBC's maximum (46 h)
            )),
            (c.ids["DRIVE_DIAG"], c.pack(
                "DRIVE_DIAG",
                bad_length=e["bad_length"] & m16,
                bad_value=(e["bad_value"] + self.counters.bad_params + self.assembler.orphans) & m16,
                unknown_kind=(e["unknown_kind"] + e["bad_mux"]) & m16,
                refused_inject=self.counters.refused_inject & m16,
            )),
            (c.ids["DRIVE_DIAG2"], c.pack("DRIVE_DIAG2", stale_cmd=self.counters.stale_cmd & m16,
                                          refused_ctrl=self.counters.refused_ctrl & m16,
                                          duplicate_cmd=self.counters.duplicate_cmd & m16)),
        ]

    def stats(self) -> dict[str, Any]:
        """Everything counted, for ``--stats-json`` (tests and the soak read it)."""
        self.finish_sync()
        from dataclasses import asdict

        return {"counters": asdict(self.counters), **self.codec.counts(), "assembler_orphans": self.assembler.orphans,
                "watchdog_trips": self.watchdog_trips, "state": STATE_NAMES[self.state]}

    def safe_stop(self, now: float) -> None:
        self.finish_sync()
        self._advance(now)
        self.state, self.v_cmd = DISABLED, 0.0
