"""The 500 Hz SYNC loop: read -> update -> write at absolute deadlines, supervised.

Per tick k at deadline T_k (CLOCK_MONOTONIC, T_k = T_0 + k period, no drift):

* write SYNC(k); **read**: collect DRIVE_ENCODER and DRIVE_CURRENT carrying k until
  T_k + collect_window (other frames seen meanwhile are handled: heartbeats, SPEED_REF,
  CTRL_COMMAND);
* **update**: ``ControlCore.step`` -> V (RUNNING only);
* **write**: VOLTAGE_CMD(V, k, enable), CTRL_STATUS + CTRL_SIGNALS (decimated), then the
  core's bookkeeping (``ControlCore.update``), heartbeat and timing at 10 Hz.

After an overrun the loop does not burst: missed deadlines are counted and it waits
for the next one. States: INIT -> WAIT_DRIVE -> RUNNING, and SAFE_STOP (0 V, enable 0,
reason reported) on a lost drive heartbeat, ``missing_limit`` consecutive missing or
stale samples, a non-finite value, an ESTOP, or a latched drive (its watchdog or ESTOP:
the daemon does not fight it). ``smofc clear`` (CTRL_COMMAND CLEAR) leaves SAFE_STOP
when the cause is gone; the core starts afresh.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import time
from dataclasses import dataclass

import can

from hw.protocol import Assembler, Codec, bus_counters
from smofc_common.rtclock import sleep_until_ns
from smofc_common.sdnotify import Notifier
from smofc_daemon.core.core import RPM_PER_RAD_S, ControlCore
from smofc_daemon.core.fdi import MODE_NAMES, SAFE_STOP as MODE_SAFE_STOP
from smofc_daemon.core.reference import PROFILE_PARAMS, Reference, reference_from_params
from smofc_daemon.daemon.config import DaemonConfig
from smofc_common.timing import LoopTiming

log = logging.getLogger("smofc.daemon")

INIT, WAIT_DRIVE, RUNNING, SAFE_STOP = range(4)
STATE_NAMES = ("INIT", "WAIT_DRIVE", "RUNNING", "SAFE_STOP")
R_NONE, R_HB_LOST, R_MISSING, R_NONFINITE, R_ESTOP, R_DRIVE_LATCHED, R_SHUTDOWN, R_IMPLAUSIBLE = range(8)
REASONS = ("none", "drive_heartbeat_lost", "samples_missing", "non_finite", "estop", "drive_latched", "shutdown",
           "implausible_samples")
DRIVE_OK_STATES = (0, 1)  # DISABLED, ENABLED (2 WATCHDOG, 3 ESTOP, 4 FAULT are latched)
CONSUMED = {"DRIVE_ENCODER", "DRIVE_CURRENT", "DRIVE_HEARTBEAT", "SPEED_REF", "CTRL_COMMAND"}
RAD_S_PER_RPM = 1.0 / RPM_PER_RAD_S
NAN = float("nan")
EV_NONE, EV_DETECTION, EV_READMISSION, EV_SAFE_STOP, EV_RUNNING = range(5)  # = telemetry.ring.EVENT_CODES


@dataclass
class Counters:
    syncs: int = 0
    commands: int = 0
    missed_samples: int = 0
    stale_frames: int = 0
    refused_commands: int = 0
    detections: int = 0
    implausible_samples: int = 0  #: decoded, in the DBC's range, but not physical (loop.max_*)
    implausible_heartbeats: int = 0  #: DRIVE_HEARTBEATs whose uptime did not follow our clock


class Throttle:
    """At most one log line per ``interval`` s per key; counts what it held back."""

    def __init__(self, interval: float = 5.0):
        self.interval = interval
        self._next: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def warn(self, key: str, msg: str, *args) -> None:
        now = time.monotonic()
        if now >= self._next.get(key, 0.0):
            held = self._held.pop(key, 0)
            log.warning(msg + (f" (+{held} more)" if held else ""), *args)
            self._next[key] = now + self.interval
        else:
            self._held[key] = self._held.get(key, 0) + 1


class Daemon:
    def __init__(self, cfg: DaemonConfig, bus: can.BusABC, notifier: Notifier | None = None):
        self.cfg = cfg
        self.bus = bus
        self.codec = Codec(accept=CONSUMED)
        self.notifier = notifier or Notifier()
        self.period_ns = int(round(cfg.core.period * 1e9))
        self.state = INIT
        self.reason = R_NONE
        self.core = ControlCore(cfg.core)
        self.timing = LoopTiming()
        self.counters = Counters()
        self.assembler = Assembler()
        self.throttle = Throttle()
        self.stop_requested = False
        self.drive_state: int | None = None
        self.drive_hb_ns: int | None = None
        self._drive_uptime: float | None = None
        self._clear_requested = False
        self._good_in_row = 0
        self._missing_in_row = 0
        self._implausible_in_row = 0  #: of those, ticks whose samples were refused as implausible
        self._k_start = 0
        self._ready_sent = False
        self._last_v = 0.0
        self._last_cmd_delay: float | None = None
        self._k_last_sample: int | None = None
        self._last_out = None
        self._pending_ref: Reference | None = None
        self._profiles = self.codec.choices("SPEED_REF", "profile")
        self._commands = self.codec.choices("CTRL_COMMAND", "command")
        wd = self.notifier.watchdog_usec
        self._wd_interval_ns = wd * 500 if wd else 0  # half of WatchdogSec
        self._next_wd_ns = 0
        self._next_hb_ns = 0
        self._next_status_ns = 0
        self.ticks = 0
        self._last_counter = 0
        #: telemetry ring (smofc_daemon.telemetry.ring.RingWriter) or None: one push per period
        self.telemetry = None
        self._telemetry_owner = None
        self._event = EV_NONE
        self.exec_ns = 0
        self._last_t0 = 0
        # flight recorder: the last 64 ticks, preallocated (no per-tick allocation)
        self._fr_k, self._fr_wake, self._fr_read, self._fr_have = [0] * 64, [0.0] * 64, [0.0] * 64, [0] * 64
        self._fr_pos = 0

    # ------------------------------------------------------------- supervision
    def _enter(self, state: int, reason: int = R_NONE) -> None:
        if state == self.state and reason == self.reason:
            return
        if state == SAFE_STOP:
            log.warning("SAFE_STOP: %s (0 V, enable off); last ticks (k: wake us, read us, answers): %s",
                        REASONS[reason], self.flight_record())
        else:
            log.info("%s -> %s", STATE_NAMES[self.state], STATE_NAMES[state])
        self.state, self.reason = state, reason
        if state in (SAFE_STOP, RUNNING):
            self._event = EV_SAFE_STOP if state == SAFE_STOP else EV_RUNNING
        self.notifier.status(self.status_text())

    def flight_record(self, n: int = 12) -> str:
        """The last ``n`` ticks from the flight recorder ring, oldest first."""
        size = len(self._fr_k)
        out = []
        for j in range(min(n, self.ticks)):
            i = (self._fr_pos - min(n, self.ticks) + j) % size
            out.append(f"{self._fr_k[i]}: {self._fr_wake[i]:.0f}/{self._fr_read[i]:.0f}/{self._fr_have[i]}")
        return ", ".join(out)

    def status_text(self) -> str:
        mode = MODE_NAMES[self.core.fdi.mode] if self.state == RUNNING else MODE_NAMES[MODE_SAFE_STOP] if self.state == SAFE_STOP else "-"
        reason = f" ({REASONS[self.reason]})" if self.state == SAFE_STOP else ""
        return f"{STATE_NAMES[self.state]}{reason} mode={mode} overruns={self.timing.overruns}"

    def _start_core(self, k: int) -> None:
        self.core = ControlCore(self.cfg.core)
        self._k_last_sample = None
        if self._pending_ref is not None:
            self.core.set_reference(self._pending_ref)
        self._k_start = k

    # ---------------------------------------------------------------- frames
    def _handle(self, name: str, v: dict, k: int, got: dict) -> None:
        if name in ("DRIVE_ENCODER", "DRIVE_CURRENT"):
            if v["counter"] == (k & 0xFFFF):
                got[name] = v
            else:
                self.counters.stale_frames += 1
        elif name == "DRIVE_HEARTBEAT":
            now = time.monotonic_ns()
            up = float(v["uptime"])
            if self.drive_hb_ns is not None and self._drive_uptime is not None:
                # End-to-end check (as AUTOSAR E2E counters): the drive's uptime must
                # advance with our clock. CAN does not say who sent a frame; a forged or
                # replayed heartbeat would otherwise latch us (state) or keep a dead drive
                # alive (liveness). After a silence longer than the timeout any uptime is
                # taken: a restarted drive starts again from 0.
                silent = (now - self.drive_hb_ns) / 1e9
                if silent <= self.cfg.loop.drive_heartbeat_timeout and abs(up - (self._drive_uptime + silent)) > 0.5:
                    self.counters.implausible_heartbeats += 1
                    return
            self._drive_uptime = up
            self.drive_state = int(v["state"])
            self.drive_hb_ns = now
        elif name == "SPEED_REF":
            done = self.assembler.feed(v)
            if done is not None:
                self._on_speed_ref(done, k)
        elif name == "CTRL_COMMAND":
            if int(v["target"]) not in (0, 1):
                return
            if not self.cfg.security.accept_remote_commands:
                self.counters.refused_commands += 1
                self.throttle.warn("refused", "CTRL_COMMAND refused: accept_remote_commands is false")
                return
            cmd = self._commands.get(int(v["command"]))
            if cmd == "ESTOP":
                self._enter(SAFE_STOP, R_ESTOP)
            elif cmd == "CLEAR":
                self._clear_requested = True

    def _on_speed_ref(self, done, k: int) -> None:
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
            t_now = (k - self._k_start) * self.cfg.core.period if self.state == RUNNING else 0.0
            rc = reference_from_params(profile, dict(zip(names, params)), start_s=t_now)
        except ValueError as exc:
            self.throttle.warn("badref", "SPEED_REF ignored: %s", exc)
            return
        # kept for a restart of the core (it starts at t = 0); the running one starts now
        self._pending_ref = Reference(dataclasses.replace(rc, start_s=0.0))
        if self.state == RUNNING:
            self.core.set_reference(Reference(rc))
        log.info("reference: %s %s", profile, dict(zip(names, params)))

    # ------------------------------------------------------------------ tick
    def tick(self, k: int, deadline_ns: int) -> None:
        c, codec, bus = self.counters, self.codec, self.bus
        t0 = time.monotonic_ns()
        counter = k & 0xFFFF
        bus.send(codec.encode("SYNC", strict=False, counter=counter))
        self._last_counter = counter
        c.syncs += 1
        t_sync = time.monotonic_ns()
        got: dict = {}
        # The window runs from the SYNC actually sent: after a late wake-up the drive
        # still gets its full window (the overrun logic, not the read, skips cycles).
        window_end = t_sync + int(self.cfg.loop.collect_window * 1e9)
        spin = self.cfg.loop.spin_wait
        while len(got) < 2:
            left = (window_end - time.monotonic_ns()) / 1e9
            if left <= 0:
                break
            # Poll rather than sleep for the answers (spin_wait): they come within a
            # few hundred microseconds, and waking a sleeping process costs ~150 us here.
            msg = bus.recv(timeout=0.0 if spin else left)
            if msg is None:
                if spin:
                    continue
                break
            d = codec.decode(msg)
            if d is not None:
                self._handle(d[0], d[1], k, got)
        t_read = time.monotonic_ns()
        i = self._fr_pos
        self._fr_k[i], self._fr_wake[i], self._fr_read[i], self._fr_have[i] = k, (t0 - deadline_ns) / 1e3, (t_read - t_sync) / 1e3, len(got)
        self._fr_pos = (i + 1) % 64

        now_ns = t_read
        implausible = False
        if len(got) == 2:
            lp = self.cfg.loop
            if abs(got["DRIVE_ENCODER"]["speed_meas"]) > lp.max_speed_rpm or abs(got["DRIVE_CURRENT"]["current"]) > lp.max_current_a:
                # beyond what this motor or the ADC can produce: a broken frame source, not
                # a speed; not used, counted, and like a missing sample it leads to SAFE_STOP
                c.implausible_samples += 1
                implausible = True
                got.clear()
        # supervision of the drive
        hb_age = None if self.drive_hb_ns is None else (now_ns - self.drive_hb_ns) / 1e9
        have = len(got) == 2
        if have:
            self._missing_in_row = 0
            self._implausible_in_row = 0
        else:
            self._missing_in_row += 1
            self._implausible_in_row += implausible
            c.missed_samples += 1
        if self.state == RUNNING:
            if self._missing_in_row >= self.cfg.loop.missing_limit:
                # The reason names the run of bad ticks, not its last tick: on a loaded
                # host some ticks of a run of implausible samples are merely late, and
                # "samples_missing" would hide the broken frame source.
                self._enter(SAFE_STOP, R_IMPLAUSIBLE if self._implausible_in_row else R_MISSING)
            elif hb_age is not None and hb_age > self.cfg.loop.drive_heartbeat_timeout:
                self._enter(SAFE_STOP, R_HB_LOST)
            elif self.drive_state is not None and self.drive_state not in DRIVE_OK_STATES:
                self._enter(SAFE_STOP, R_DRIVE_LATCHED)
        cause_gone = (have and self._good_in_row >= self.cfg.loop.start_ticks and hb_age is not None
                      and hb_age <= self.cfg.loop.drive_heartbeat_timeout)
        self._good_in_row = self._good_in_row + 1 if have else 0
        if self.state in (INIT, WAIT_DRIVE):
            if self.state == INIT:
                self._enter(WAIT_DRIVE)
            if cause_gone and self.drive_state in DRIVE_OK_STATES:
                self._start_core(k)
                self._enter(RUNNING)
        elif self.state == SAFE_STOP and (self._clear_requested or self.cfg.loop.auto_recover):
            if cause_gone and self.drive_state in DRIVE_OK_STATES + (2,):
                # WATCHDOG (2) is acknowledged by our enable = 0 commands; ESTOP/FAULT need their own clear
                self._start_core(k)
                self._enter(RUNNING)
                log.info("cleared: RUNNING again")
            elif self._clear_requested:
                self.throttle.warn("clear", "clear refused: cause still present (%s)", REASONS[self.reason])
        self._clear_requested = False

        # update
        out = None
        if self.state == RUNNING and have:
            t = (k - self._k_start) * self.cfg.core.period
            w_meas = got["DRIVE_ENCODER"]["speed_meas"] * RAD_S_PER_RPM
            i_meas = got["DRIVE_CURRENT"]["current"]
            # the last command left this long after its SYNC: that is how long the
            # previous voltage held into the step the new sample closes
            out = self.core.step(t, w_meas, i_meas, command_delay=self._last_cmd_delay,
                                 periods=k - self._k_last_sample if self._k_last_sample is not None else 1)
            self._k_last_sample = k
            if not out.finite:
                self._enter(SAFE_STOP, R_NONFINITE)
                out = None
            elif out.event is not None:
                e = out.event
                if e.kind == "detection":
                    c.detections += 1
                self._event = EV_DETECTION if e.kind == "detection" else EV_READMISSION
                log.info("%s at tick %d, t = %.3f s: %s", e.kind, e.tick, e.t, e.reason)
        t_update = time.monotonic_ns()

        # write
        enable = self.state == RUNNING
        v = out.voltage if out is not None else (self._last_v if enable else 0.0)
        if not enable:
            v = 0.0
        bus.send(codec.encode("VOLTAGE_CMD", strict=False, voltage=max(-100.0, min(100.0, v)), counter=counter,
                              enable=int(enable)))
        self._last_cmd_delay = (time.monotonic_ns() - t_sync) / 1e9
        self.timing.cmd.add(self._last_cmd_delay * 1e6)
        c.commands += 1
        self._last_v = v
        if out is not None:
            self._last_out = out
            if (k - self._k_start) % self.cfg.loop.status_decimation == 0:
                self._send_status(out, counter)
            self.core.update()
        elif (k % self.cfg.loop.status_decimation) == 0:
            self._send_status(None, counter)
        t_write = time.monotonic_ns()

        tm = self.timing
        tm.wake.add((t0 - deadline_ns) / 1e3)
        tm.read.add((t_read - t_sync) / 1e3)
        tm.update.add((t_update - t_read) / 1e3)
        tm.write.add((t_write - t_update) / 1e3)
        self.exec_ns = (t_sync - t0) + (t_write - t_read)
        tm.exec.add(self.exec_ns / 1e3)
        if self._last_t0:
            tm.period.add((t0 - self._last_t0) / 1e3)  # wake to wake: the period as lived
        self._last_t0 = t0
        if self.telemetry is not None:
            self._push(k, deadline_ns, out, got, (t0 - deadline_ns) / 1e3)
        if self._ready_sent is False and self.state == RUNNING and out is not None:
            self.notifier.ready(self.status_text())
            self._ready_sent = True
        self.ticks += 1

    def attach_telemetry(self, telemetry) -> None:
        """``telemetry``: a :class:`smofc_daemon.telemetry.process.Telemetry`."""
        self._telemetry_owner = telemetry
        self.telemetry = telemetry.ring

    def _push(self, k: int, deadline_ns: int, out, got: dict, wake_us: float) -> None:
        """This tick into the telemetry ring: a few microseconds, never blocks."""
        t = k * self.cfg.core.period
        mode = (self.core.fdi.mode if self.state == RUNNING else MODE_SAFE_STOP) if self.state in (RUNNING, SAFE_STOP) else NAN
        enc, cur = got.get("DRIVE_ENCODER"), got.get("DRIVE_CURRENT")
        w_meas = enc["speed_meas"] if enc is not None else NAN
        i_meas = cur["current"] if cur is not None else NAN
        tm = self.timing
        if out is not None:
            r = RPM_PER_RAD_S
            self.telemetry.push(k, t, time.time(), self.state, self.reason, mode, out.w_ref * r, w_meas, out.w_hat * r,
                                out.residual_rpm, out.threshold_rpm, out.i_ref, i_meas, out.voltage,
                                out.sigma_w, out.sigma_i, wake_us, self.exec_ns / 1e3, tm.overruns, self._event)
        else:
            self.telemetry.push(k, t, time.time(), self.state, self.reason, mode, NAN, w_meas, NAN, NAN, NAN, NAN, i_meas,
                                self._last_v if self.state == RUNNING else 0.0, NAN, NAN, wake_us,
                                self.exec_ns / 1e3, tm.overruns, self._event)
        self._event = EV_NONE

    def _push_skipped(self, k0: int, n: int) -> None:
        """Cycles skipped after an overrun: one row each (no sample, no command), so the
        recording's timeline has every period and shows the gap."""
        wall = time.time()
        h = self.cfg.core.period
        for j in range(min(n, 1000)):
            k = k0 + j
            self.telemetry.push(k, k * h, wall, self.state, self.reason, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN,
                                NAN, NAN, self.timing.overruns, EV_NONE)

    def _send_status(self, out, counter: int) -> None:
        codec, bus = self.codec, self.bus
        if out is None:
            # no sample this tick: repeat the last estimate with the mode in force
            lo = self._last_out if self.state == RUNNING else None
            mode = self.core.fdi.mode if self.state == RUNNING else MODE_SAFE_STOP
            bus.send(codec.encode("CTRL_STATUS", mode=mode,
                                  omega_hat=max(-5242.0, min(5242.0, lo.w_hat * RPM_PER_RAD_S)) if lo else 0.0,
                                  residual=min(lo.residual_rpm, 409.5) if lo else 0.0,
                                  threshold=min(lo.threshold_rpm, 409.5) if lo else 0.0, counter=counter))
            return
        lim = 5242.0
        bus.send(codec.encode("CTRL_STATUS", strict=False, mode=out.mode, omega_hat=max(-lim, min(lim, out.w_hat * RPM_PER_RAD_S)),
                              residual=min(out.residual_rpm, 409.5), threshold=min(out.threshold_rpm, 409.5),
                              counter=counter))
        rls = self.core.rls
        bus.send(codec.encode("CTRL_SIGNALS", strict=False, w_ref=max(-lim, min(lim, out.w_ref * RPM_PER_RAD_S)),
                              i_ref=max(-32.0, min(32.0, out.i_ref)), voltage=out.voltage,
                              rls_r=min(rls.R, 2.55) if rls is not None else 0.0))

    def stats(self) -> dict:
        """Everything counted (``--timing-json``): counters, frames by kind, the transport's."""
        return {"counters": dataclasses.asdict(self.counters), **self.codec.counts(),
                "assembler_orphans": self.assembler.orphans, "bus": bus_counters(self.bus)}

    def housekeeping(self, now_ns: int) -> None:
        """Heartbeat, timing report, systemd watchdog and status: after the tick's write."""
        if now_ns >= self._next_hb_ns:
            self._next_hb_ns = now_ns + 100_000_000
            tm = self.timing
            mode = self.core.fdi.mode if self.state == RUNNING else MODE_SAFE_STOP
            m16 = 0xFFFF
            self.bus.send(self.codec.encode("CTRL_HEARTBEAT", state=self.state, mode=mode,
                                            overruns=tm.overruns & 0xFFFFFF, missed_samples=self.counters.missed_samples & m16,
                                            reason=self.reason))
            self.bus.send(self.codec.encode("CTRL_TIMING", wake_p99=min(tm.wake.percentile(0.99), 65535),
                                            exec_p99=min(tm.exec.percentile(0.99), 65535),
                                            wake_max=min(tm.wake.max_us, 65535), missed_cycles=tm.missed_cycles & m16))
            e = self.codec.errors
            c = self.counters
            self.bus.send(self.codec.encode("CTRL_DIAG", bad_length=e["bad_length"] & m16,
                                            bad_value=(e["bad_value"] + e["bad_mux"] + e["unknown_kind"]
                                                       + c.implausible_samples + self.assembler.orphans) & m16,
                                            stale_frames=(c.stale_frames + c.implausible_heartbeats) & m16,
                                            refused=c.refused_commands & m16))
            gc.collect(0)
            if self._telemetry_owner is not None:
                self._telemetry_owner.check()
        if self._wd_interval_ns and now_ns >= self._next_wd_ns:
            self._next_wd_ns = now_ns + self._wd_interval_ns
            self.notifier.watchdog()
        if now_ns >= self._next_status_ns:
            self._next_status_ns = now_ns + 1_000_000_000
            self.notifier.status(self.status_text())
            if self.timing.overruns:
                self.throttle.warn("overrun", "%d overruns, %d missed cycles so far", self.timing.overruns,
                                   self.timing.missed_cycles)

    # ------------------------------------------------------------------- run
    def run(self) -> int:
        period = self.period_ns
        t_start = time.monotonic_ns() + period
        k = 0
        deadline = t_start
        early = int(self.cfg.loop.wake_early * 1e9)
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
            self.safe_shutdown(k)
        return 0

    def safe_shutdown(self, k: int) -> None:
        """0 V with enable off, whatever happened; then say goodbye."""
        self.reason = R_SHUTDOWN if self.reason == R_NONE or self.state != SAFE_STOP else self.reason
        self.state = SAFE_STOP
        self.notifier.stopping()
        for n in range(2):
            try:
                # the counter of the last SYNC: the drive applies only the current cycle's command
                self.bus.send(self.codec.encode("VOLTAGE_CMD", voltage=0.0, counter=self._last_counter, enable=0))
            except Exception:  # noqa: BLE001 - the bus may be gone; nothing else can be done
                pass
        try:
            self.bus.send(self.codec.encode("CTRL_HEARTBEAT", state=SAFE_STOP, mode=MODE_SAFE_STOP,
                                            overruns=self.timing.overruns & 0xFFFFFF,
                                            missed_samples=self.counters.missed_samples & 0xFFFF, reason=R_SHUTDOWN))
        except Exception:  # noqa: BLE001
            pass
        log.info("stopped: last command 0 V, enable off; timing %s", _short(self.timing.summary()))


def _short(summary: dict) -> str:
    return ", ".join(f"{k} p99 {v['p99_us']:.0f} us" for k, v in summary.items() if isinstance(v, dict) and v["n"]) + \
        f", overruns {summary['overruns']}, missed {summary['missed_cycles']}"


__all__ = ["Daemon", "STATE_NAMES", "REASONS"]
