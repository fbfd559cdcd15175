"""The controller node: the daemon's logic with no I/O (frames and times in, frames out).

One tick k, as the real-time shell (``loop.py``) drives it::

    begin(k)                 -> the SYNC frame; a new collect window
    on_frame(...)            for each frame received in the window; True once both
                             samples of tick k are in (the shell may stop waiting)
    end(k, now)              -> VOLTAGE_CMD: plausibility, supervision, ControlCore.step
    after(k, command_delay)  -> CTRL_STATUS / CTRL_SIGNALS; ControlCore.update
    periodic(now, timing)    -> CTRL_HEARTBEAT / CTRL_TIMING / CTRL_DIAG at 10 Hz

A frame is ``(arbitration id, data)``; times are CLOCK_MONOTONIC nanoseconds handed in
by the shell (tests hand in exact ones). The node never sleeps, reads a clock or touches
a socket, so every supervision rule can be tested in exact time with no bus.

Supervision (the states, the causes of a stop, when a stop ends) is one state machine,
``supervision.Supervisor``, with its rules in one table (``supervision.RULES``); the node
feeds it each tick's samples, the drive's heartbeats and the operator's commands, and
restarts the core when it enters RUNNING. The core restarts from the measured speed and
current (observer state) and its reference rejoins from the measured speed over
``restart_ramp_s``: no speed step, no detection from the restart. A CLEAR to a RUNNING loop
whose detector latched on the estimate (``fdi.latch``) returns the feedback to the sensor
if the residual allows it (below the level of an automatic re-admission), else it is
refused; refusals are logged and counted (``refused_clears``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any, Callable

from smofc_protocol.protocol import Assembler, Codec, bus_counters, cycle_time_s
from smofc_common.units import RAD_S_PER_RPM
from smofc_daemon.core.core import ControlCore, CoreInterface, CoreOutput
from smofc_daemon.core.fdi import ESTIMATED, MODE_NAMES, SAFE_STOP as MODE_SAFE_STOP
from smofc_daemon.core.reference import PROFILE_PARAMS, Reference, Rejoin, reference_from_params
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.events import EV_DETECTION, EV_NONE, EV_READMISSION, EV_RUNNING, EV_SAFE_STOP
from smofc_daemon.daemon.supervision import R_SHUTDOWN, REASONS, RUNNING, SAFE_STOP, STATE_NAMES, Supervisor

log = logging.getLogger("smofc.daemon")

#: CTRL_HEARTBEAT's period (with CTRL_TIMING and CTRL_DIAG), from the DBC, ns
HEARTBEAT_PERIOD_NS = round(cycle_time_s("CTRL_HEARTBEAT") * 1e9)
#: ticks in a row with two answers of one kind to their SYNC before a duplicate node ID is
#: declared (two drives on one ID answer every SYNC twice: 6 ms at 500 Hz)
DUPLICATE_TICKS = 3
CONSUMED = {"DRIVE_ENCODER", "DRIVE_CURRENT", "DRIVE_HEARTBEAT", "SPEED_REF", "CTRL_COMMAND"}
NAN = float("nan")

Frame = tuple[int, bytes]


@dataclass
class Counters:
    syncs: int = 0  #: ticks run: one SYNC and one VOLTAGE_CMD each
    missed_samples: int = 0
    stale_frames: int = 0
    refused_commands: int = 0
    detections: int = 0
    implausible_samples: int = 0  #: decoded, in the DBC's range, but not physical (loop.max_*)
    implausible_heartbeats: int = 0  #: DRIVE_HEARTBEATs whose uptime did not follow our clock
    refused_clears: int = 0  #: CLEARs refused: the cause of the stop, or the sensor's fault, still present
    #: a second DRIVE_ENCODER or DRIVE_CURRENT with one SYNC's counter: two drives on this node ID
    duplicate_answers: int = 0


class AxisLog(logging.LoggerAdapter):  # type: ignore[type-arg]  # generic only in the stubs
    """The daemon's log with the axis named in front ("axis 2: ") once the loop carries
    more than one (:meth:`ControllerNode.name_axis`); a single axis's lines are as they were."""

    def __init__(self, logger: logging.Logger):
        super().__init__(logger, {})
        self.prefix = ""

    def process(self, msg: Any, kwargs: Any) -> tuple[Any, Any]:
        return f"{self.prefix}{msg}", kwargs


class Throttle:
    """At most one log line per ``interval`` s per key; counts what it held back."""

    def __init__(self, interval: float = 5.0,
                 logger: logging.Logger | logging.LoggerAdapter | None = None):  # type: ignore[type-arg]
        self.log = logger or log
        self.interval = interval
        self._next: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def warn(self, key: str, msg: str, *args: Any) -> None:
        now = time.monotonic()  # only when a line may be logged, never what the loop does
        if now >= self._next.get(key, 0.0):
            held = self._held.pop(key, 0)
            self.log.warning(msg + (f" (+{held} more)" if held else ""), *args)
            self._next[key] = now + self.interval
        else:
            self._held[key] = self._held.get(key, 0) + 1


class ControllerNode:
    """Gates, supervision, the core call and the frames to send (module docstring)."""

    def __init__(self, cfg: DaemonConfig, codec: Codec | None = None,
                 on_transition: Callable[[int, int, int], None] | None = None,
                 core_factory: Callable[..., CoreInterface] = ControlCore, node: int = 1):
        self.cfg = cfg
        #: builds what runs each tick from cfg.core: the control core, or another step
        #: function with its interface (smofc_daemon.identify's experiments)
        self._core_factory = core_factory
        self.codec = codec or Codec(accept=CONSUMED, node=node)
        #: this axis's node ID: its drive's, and its own frames' (smofc_protocol.addressing)
        self.node_id = self.codec.node
        #: set by the shell each tick: another axis is stopped by its own cause (loop.stop_together)
        self.peer_stopped = False
        self._duplicate = False
        self._duplicate_in_row = 0  #: ticks in a row with a second answer of one kind
        #: called as on_transition(old state, new state, reason) (the shell logs, notifies)
        self.on_transition = on_transition
        self.period_ns = int(round(cfg.core.period_s * 1e9))
        #: typed by its interface: commissioning runs its experiments here (identify/experiments.py)
        self.core: CoreInterface = core_factory(cfg.core)
        self.counters = Counters()
        self.assembler = Assembler()
        self.log = AxisLog(log)
        self.throttle = Throttle(logger=self.log)
        self._clear_target: int | None = None  #: a CLEAR of this tick (its CTRL_COMMAND target)
        self.supervisor = Supervisor(cfg.loop, self._transition, lambda restart: self._start_core(self._k, restart),
                                     logger=self.log)
        self._k_start = 0
        self._last_v = 0.0
        self._last_cmd_delay: float | None = None
        self._k_last_sample: int | None = None
        self._last_out: CoreOutput | None = None
        self._pending_ref: Reference | None = None
        self._profiles = self.codec.choices("SPEED_REF", "profile")
        self._commands = self.codec.choices("CTRL_COMMAND", "command")
        self.last_counter = 0  #: the counter of the last SYNC
        self._next_hb_ns = 0
        #: this tick: the samples in (values), the core's output, what the loop measured
        self._enc: dict[str, Any] | None = None
        self._cur: dict[str, Any] | None = None
        self.out: CoreOutput | None = None
        self.w_meas_rpm = NAN
        self.i_meas = NAN
        self.voltage = 0.0  #: the command of this tick, V
        self.event = EV_NONE  #: what telemetry marks on this tick (consumed by the shell)
        self._k = 0
        c, lay = self.codec, self.codec.layouts
        self._id_enc, self._id_cur = c.ids["DRIVE_ENCODER"], c.ids["DRIVE_CURRENT"]
        self._dec_enc, self._dec_cur = lay["DRIVE_ENCODER"].decode, lay["DRIVE_CURRENT"].decode
        self._id_sync, self._pack_sync = c.ids["SYNC"], lay["SYNC"].encode
        self._id_cmd, self._pack_cmd = c.ids["VOLTAGE_CMD"], lay["VOLTAGE_CMD"].encode
        self._id_status, self._pack_status = c.ids["CTRL_STATUS"], lay["CTRL_STATUS"].encode
        self._id_signals, self._pack_signals = c.ids["CTRL_SIGNALS"], lay["CTRL_SIGNALS"].encode
        self._decoded = c.decoded

    # ------------------------------------------------------------- supervision
    @property
    def state(self) -> int:
        """The wire's state (CTRL_HEARTBEAT)."""
        return self.supervisor.state

    @property
    def reason(self) -> int:
        return self.supervisor.reason

    @property
    def latched(self) -> bool:
        """The SAFE_STOP waits for an operator CLEAR (CTRL_HEARTBEAT latched)."""
        return self.supervisor.latched

    @property
    def drive_state(self) -> int | None:
        return self.supervisor.drive_state

    @property
    def transitions(self) -> list[tuple[int, float, str, str, str]]:
        return self.supervisor.transitions

    @property
    def safe_stops(self) -> int:
        return self.supervisor.safe_stops

    @property
    def complete(self) -> bool:
        """Both samples of this tick are in."""
        return self._enc is not None and self._cur is not None

    def _transition(self, old: int, state: int, reason: int) -> None:
        if state in (SAFE_STOP, RUNNING):
            self.event = EV_SAFE_STOP if state == SAFE_STOP else EV_RUNNING
        if self.on_transition is not None:
            self.on_transition(old, state, reason)

    @property
    def mode(self) -> int:
        """The feedback mode reported: the core's while RUNNING, else SAFE_STOP."""
        return self.core.mode if self.state == RUNNING else MODE_SAFE_STOP

    def status_text(self, overruns: int = 0) -> str:
        mode = MODE_NAMES[self.mode] if self.state in (RUNNING, SAFE_STOP) else "-"
        reason = (f" ({REASONS[self.reason]}{', latched' if self.latched else ''})" if self.state == SAFE_STOP
                  else "")
        return f"{STATE_NAMES[self.state]}{reason} mode={mode} overruns={overruns}"

    def _start_core(self, k: int, restart: bool) -> None:
        """A fresh core whose observer starts at the measured current and speed. At the
        first start the reference's time starts now; on a restart after SAFE_STOP it runs
        on (the operator's profile did not stop) and is rejoined from the measured speed."""
        old = self.core
        self.core = self._core_factory(self.cfg.core)
        w = self.w_meas_rpm * RAD_S_PER_RPM
        # A stop does not clear a detection: a sensor judged faulty and not re-admitted
        # stays out of the feedback after the restart, and the observer starts from its
        # own last estimate, not from the reading it distrusts (a soak found the restart
        # on a disconnected sensor: the observer seeded at 0 rpm while the motor turned,
        # the fault detected again only 52 samples later)
        on_estimate = restart and old is not None and old.mode == ESTIMATED
        if on_estimate:
            w = old.w_hat
        self.core.restart(self.i_meas, w, on_estimate)
        self._k_last_sample = None
        if restart:
            t = (k - self._k_start) * self.cfg.core.period_s
            ref = old.reference
            if ref is not None:  # a sequence without one (commissioning's) has nothing to rejoin
                self.core.set_reference(Rejoin(ref, w, t, self.cfg.loop.restart_ramp_s))
            if old is not None:
                self.core.take_winding(old, t)  # the copper stays warm through a stop
        else:
            if self._pending_ref is not None:
                self.core.set_reference(self._pending_ref)
            self._k_start = k

    # ---------------------------------------------------------------- frames
    def begin(self, k: int) -> Frame:
        """Tick k starts: its SYNC frame (send it first), a new collect window."""
        counter = k & 0xFFFF
        self._k = k
        self.last_counter = counter
        self._enc = self._cur = None
        self.counters.syncs += 1
        return self._id_sync, self._pack_sync(counter=counter)

    def on_frame(self, arbitration_id: int, data: bytes, flags: int, now_ns: int) -> bool:
        """One frame received in tick k's window at ``now_ns``; True once both samples are in."""
        if not flags and (arbitration_id == self._id_enc or arbitration_id == self._id_cur):
            # the hot path: the two answers of the tick, compiled decode
            enc = arbitration_id == self._id_enc
            v = (self._dec_enc if enc else self._dec_cur)(data)
            if v.__class__ is dict:
                self._decoded["DRIVE_ENCODER" if enc else "DRIVE_CURRENT"] += 1
                return self._sample(enc, v)
        d = self.codec.decode_frame(arbitration_id, data, flags)
        if d is not None:
            self.handle(d[0], d[1], now_ns)
        return self._enc is not None and self._cur is not None

    def _sample(self, enc: bool, v: dict[str, Any]) -> bool:
        """A decoded DRIVE_ENCODER (``enc``) or DRIVE_CURRENT: this tick's sample if its
        counter is this tick's SYNC's, else stale. True once both samples are in."""
        if v["counter"] == self.last_counter:
            if (self._enc if enc else self._cur) is not None:
                # one SYNC, one answer of each kind per node: a second is a second drive
                # configured as this node (judged in end(): the feedback is not ours)
                self.counters.duplicate_answers += 1
                self._duplicate = True
            elif enc:
                self._enc = v
            else:
                self._cur = v
        else:
            self.counters.stale_frames += 1
        return self._enc is not None and self._cur is not None

    def handle(self, name: str, v: dict[str, Any], now_ns: int) -> None:
        """A decoded frame that is not one of this tick's samples."""
        if name in ("DRIVE_ENCODER", "DRIVE_CURRENT"):
            self._sample(name == "DRIVE_ENCODER", v)
        elif name == "DRIVE_HEARTBEAT":
            if not self.supervisor.drive_heartbeat(int(v["state"]), float(v["uptime"]), now_ns):
                self.counters.implausible_heartbeats += 1
        elif name == "SPEED_REF":
            done = self.assembler.feed(v)
            if done is not None:
                self._on_speed_ref(done, self._k)
        elif name == "CTRL_COMMAND":
            if int(v["target"]) not in (0, 1):
                return
            if not self.cfg.security.accept_remote_commands:
                self.counters.refused_commands += 1
                self.throttle.warn("refused", "CTRL_COMMAND refused: accept_remote_commands is false")
                return
            cmd = self._commands.get(int(v["command"]))
            if cmd == "ESTOP":
                self.supervisor.event("estop", self._k, now_ns)
            elif cmd == "CLEAR":
                self._clear_target = int(v["target"])  # judged at the end of the window

    def _clear_running(self, k: int) -> None:
        """An operator CLEAR to a RUNNING loop: the feedback back to the sensor, if the
        residual allows it."""
        if self.core.mode != ESTIMATED:
            self.log.info("clear: nothing to clear (RUNNING on the sensor)")
            return
        ev, why = self.core.clear((k - self._k_start) * self.cfg.core.period_s)
        if ev is None:
            self.counters.refused_clears += 1
            self.throttle.warn("clear", "clear refused: the speed sensor is still faulty (%s)", why)
            return
        self.event = EV_READMISSION
        self.log.info("clear accepted: feedback back to the sensor at tick %d (residual %.2f rpm)", k, ev.residual_rpm)

    def _on_speed_ref(self, done: tuple[dict[str, Any], list[float]], k: int) -> None:
        header, params = done
        if not self.cfg.security.accept_remote_reference:
            self.counters.refused_commands += 1
            self.throttle.warn("refused", "SPEED_REF refused: accept_remote_reference is false")
            return
        profile = self._profiles.get(int(header["profile"]), "?")
        names = PROFILE_PARAMS.get(profile, ())
        try:
            if len(params) > len(names):
                raise ValueError(f"{len(params)} parameters for {profile}, at most {len(names)}")
            t_now = (k - self._k_start) * self.cfg.core.period_s if self.state == RUNNING else 0.0
            rc = reference_from_params(profile, dict(zip(names, params)), start_s=t_now)
        except ValueError as exc:
            self.throttle.warn("badref", "SPEED_REF ignored: %s", exc)
            return
        # kept for a restart of the core (it starts at t = 0); the running one starts now
        self._pending_ref = Reference(dataclasses.replace(rc, start_s=0.0))
        if self.state == RUNNING:
            self.core.set_reference(Reference(rc))
        self.log.info("reference: %s %s", profile, dict(zip(names, params)))

    # ------------------------------------------------------------------ tick
    def end(self, k: int, now_ns: int, bus_lost: bool = False) -> Frame:
        """The window of tick k is over at ``now_ns``: supervision and the core step; the
        VOLTAGE_CMD to send at once (0 V, enable 0 unless RUNNING). ``bus_lost``: the
        shell's transport cannot carry frames now (bus-off, link down)."""
        c, lp = self.counters, self.cfg.loop
        enc, cur = self._enc, self._cur
        have = enc is not None and cur is not None
        implausible = False
        if enc is not None and cur is not None and (abs(enc["speed_meas"]) > lp.max_speed_rpm
                                                    or abs(cur["current"]) > lp.max_current_a):
            # beyond what this motor or the ADC can produce: a broken frame source, not a
            # speed; not used, counted, and like a missing sample it leads to SAFE_STOP
            c.implausible_samples += 1
            implausible = True
            have = False
        self.w_meas_rpm = enc["speed_meas"] if have and enc is not None else NAN
        self.i_meas = cur["current"] if have and cur is not None else NAN
        if not have:
            c.missed_samples += 1
        clear = self.supervisor.tick(k, now_ns, have, implausible, bus_lost, self._clear_target, self.peer_stopped)
        self._clear_target = None
        # two drives on one node ID answer every SYNC twice; a single second answer is a
        # stray or forged frame (a fuzz of the bus sends them), counted but not a stop
        self._duplicate_in_row = self._duplicate_in_row + 1 if self._duplicate else 0
        self._duplicate = False
        if self._duplicate_in_row >= DUPLICATE_TICKS:
            if self.supervisor.event("duplicate_node", k, now_ns):
                self.throttle.warn("duplicate", "node %d: two answers to one SYNC: two drives configured as one "
                                                "node ID", self.node_id)
        if clear:
            if clear == "running":
                self._clear_running(k)
            elif clear.startswith("cause"):
                self.counters.refused_clears += 1
                self.throttle.warn("clear", "clear refused: %s", clear)

        # update
        out = None
        if self.state == RUNNING and have:
            t = (k - self._k_start) * self.cfg.core.period_s
            # the last command reached the drive this long after its sample: that is how
            # long the previous voltage held into the step the new sample closes
            out = self.core.step(t, self.w_meas_rpm * RAD_S_PER_RPM, self.i_meas, command_delay=self._last_cmd_delay,
                                 periods=k - self._k_last_sample if self._k_last_sample is not None else 1)
            self._k_last_sample = k
            if not out.finite:
                self.supervisor.event("non_finite", k, now_ns)
                out = None
            elif out.event is not None:
                e = out.event
                if e.kind == "detection":
                    c.detections += 1
                self.event = EV_DETECTION if e.kind == "detection" else EV_READMISSION
                self.log.info("%s at tick %d, t = %.3f s: %s", e.kind, e.tick, e.t, e.reason)
        self.out = out
        enable = self.state == RUNNING
        # a tick without its samples (before missing_limit stops the loop): the core says
        # what to send (the control core holds the last command)
        v = 0.0 if not enable else (out.V if out is not None else self.core.missing_sample_voltage(self._last_v))
        self.voltage = v
        self._last_v = v
        # the DBC's range (+-100 V) clips; v is finite here (a non-finite output stopped above)
        return self._id_cmd, self._pack_cmd(voltage=v, counter=self.last_counter, enable=int(enable))

    def stop_for_peer(self, k: int, now_ns: int) -> Frame:
        """Another axis stopped for its own cause in this tick (``loop.stop_together``): this
        one stops too, in the same tick; its 0 V command replaces the one end() gave."""
        self.supervisor.event("axis_stopped", k, now_ns)
        self.out = None
        self.voltage = self._last_v = 0.0
        return self._off_frame()

    def _off_frame(self) -> Frame:
        """0 V with enable off, for the latest SYNC (the drive applies only its cycle's command)."""
        return self._id_cmd, self._pack_cmd(voltage=0.0, counter=self.last_counter, enable=0)

    def after(self, k: int, command_delay: float) -> list[Frame]:
        """The command has left, ``command_delay`` s after the tick's sample instant (its
        deadline): status frames and the core's bookkeeping."""
        self._last_cmd_delay = command_delay
        out = self.out
        frames: list[Frame] = []
        dec = self.cfg.loop.status_decimation
        if out is not None:
            self._last_out = out
            if (k - self._k_start) % dec == 0:
                frames = self._status(out)
            self.core.update()
        elif k % dec == 0:
            frames = self._status(None)
        return frames

    def _status(self, out: CoreOutput | None) -> list[Frame]:
        counter = self.last_counter
        if out is None:
            # no sample this tick: repeat the last estimate with the mode in force
            lo = self._last_out if self.state == RUNNING else None
            return [(self._id_status, self._pack_status(
                mode=self.mode, omega_hat=lo.w_hat if lo else 0.0, residual=lo.residual if lo else 0.0,
                threshold=lo.threshold if lo else 0.0, counter=counter))]
        # values beyond a signal's range saturate there (the DBC's [min|max])
        r_hat = self.core.R_identified
        return [(self._id_status, self._pack_status(mode=out.mode, omega_hat=out.w_hat, residual=out.residual,
                                                    threshold=out.threshold, counter=counter)),
                (self._id_signals, self._pack_signals(w_ref=out.w_ref, i_ref=out.i_ref, voltage=out.V,
                                                      rls_r=r_hat if r_hat is not None else 0.0))]

    # ------------------------------------------------------------ periodic
    def periodic(self, now_ns: int, timing: Any) -> list[Frame]:
        """CTRL_HEARTBEAT, CTRL_TIMING, CTRL_DIAG every HEARTBEAT_PERIOD_NS (``timing``: the shell's
        smofc_common.timing.LoopTiming)."""
        if now_ns < self._next_hb_ns:
            return []
        self._next_hb_ns = now_ns + HEARTBEAT_PERIOD_NS
        c, codec, m16 = self.counters, self.codec, 0xFFFF
        e = codec.errors
        tm = timing
        return [
            (codec.ids["CTRL_HEARTBEAT"], codec.pack("CTRL_HEARTBEAT", state=self.state, mode=self.mode,
                                                     overruns=tm.overruns & m16,
                                                     missed_samples=c.missed_samples & m16, reason=self.reason,
                                                     latched=int(self.state == SAFE_STOP and self.latched))),
            (codec.ids["CTRL_TIMING"], codec.pack("CTRL_TIMING", wake_p99=tm.wake.percentile(0.99),
                                                  exec_p99=tm.exec.percentile(0.99), wake_max=tm.wake.max_us,
                                                  missed_cycles=tm.missed_cycles & m16)),
            (codec.ids["CTRL_DIAG"], codec.pack("CTRL_DIAG", bad_length=e["bad_length"] & m16,
                                                bad_value=(e["bad_value"] + e["bad_mux"] + e["unknown_kind"]
                                                           + c.implausible_samples + self.assembler.orphans) & m16,
                                                stale_frames=(c.stale_frames + c.implausible_heartbeats) & m16,
                                                refused=c.refused_commands & m16)),
        ]

    def shutdown_frames(self, overruns: int = 0) -> list[Frame]:
        """0 V with enable off (twice: a frame may be lost), then a last heartbeat. The
        counter is the last SYNC's: the drive applies only the current cycle's command."""
        self.supervisor.shutdown()
        codec = self.codec
        cmd = self._off_frame()
        return [cmd, cmd, (codec.ids["CTRL_HEARTBEAT"], codec.pack(
            "CTRL_HEARTBEAT", state=SAFE_STOP, mode=MODE_SAFE_STOP, overruns=overruns & 0xFFFF,
            missed_samples=self.counters.missed_samples & 0xFFFF, reason=R_SHUTDOWN, latched=1))]

    def name_axis(self) -> None:
        """Name this axis in every line it logs (a loop of several axes: "axis 2: ...")."""
        self.log.prefix = f"axis {self.node_id}: "

    def stats(self, bus: Any = None) -> dict[str, Any]:
        """Everything counted (``--stats-json``): counters, frames by kind, supervision."""
        wait = self.supervisor.wait_drive_s()
        return {"node": self.node_id, "counters": dataclasses.asdict(self.counters), **self.codec.counts(),
                "assembler_orphans": self.assembler.orphans, **({"bus": bus_counters(bus)} if bus is not None else {}),
                "supervision": {"safe_stops": self.safe_stops, "wait_drive_max_s": round(wait, 3),
                                "heartbeats_reanchored": self.supervisor.reanchored,
                                "transitions": [dict(zip(("k", "t_s", "from", "to", "reason"), tr))
                                                for tr in self.transitions]}}


__all__ = ["ControllerNode", "CONSUMED"]
