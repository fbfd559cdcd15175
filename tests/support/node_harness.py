"""Drive a ControllerNode in exact time: a drive's frames in, the node's frames out, no bus."""

from __future__ import annotations

from hw.config import DriveConfig
from hw.drive_io import DriveIO
from smofc_protocol.protocol import Codec
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.node import ControllerNode

C = Codec()


class NodeHarness:
    """Ticks of a ControllerNode with a drive played in exact time (2 ms apart).

    Each tick: SYNC; the drive's heartbeat (10 Hz, uptime following the clock) and its
    two answers carrying the tick's counter unless told otherwise; any extra frames;
    then the window closes 1 ms after the SYNC and the command leaves 0.6 ms after it.
    The answers are the drive's own plant and sensors (hw.drive_io.DriveIO) sampled on
    the grid, the command applied 0.6 ms into the period, as over the bus."""

    def __init__(self, cfg: DaemonConfig | None = None, drive: DriveConfig | None = None):
        self.cfg = cfg or DaemonConfig()
        self.io = DriveIO(drive or DriveConfig())
        self.v_applied = 0.0
        self.node = ControllerNode(self.cfg)
        self.period_ns = self.node.period_ns
        self.t_ns = 1_000_000_000
        self.k = 0
        self.drive_state = 1  # ENABLED
        self.sent: list[tuple[str, dict]] = []  # everything the node sent, decoded
        self.drive_t0_ns = self.t_ns

    def feed(self, name: str, **values) -> None:
        m = C.encode(name, **values)
        self.node.on_frame(m.arbitration_id, bytes(m.data), 0, self.t_ns)

    def _out(self, frames) -> None:
        for a, d in frames:
            n, v = C.decode_frame(a, d)
            self.sent.append((n, v))

    def tick(self, speed: float | None | str = "plant", current: float | None = None, heartbeat: bool | None = None,
             extra=(), bus_lost: bool = False, offset_rpm: float = 0.0) -> dict:
        """One tick; ``speed``: "plant" (the sample, plus ``offset_rpm``: a sensor fault),
        a value in rpm (replacing the sample's), or None (the answers are missing); ``bus_lost``: what the shell's
        transport says (bus-off, link down). Returns the VOLTAGE_CMD."""
        node, k = self.node, self.k
        sm = self.io.sample()
        if speed == "plant":
            speed = sm.speed_meas + offset_rpm
        if current is None:
            current = sm.current
        self._out([node.begin(k)])
        if heartbeat or (heartbeat is None and k % 50 == 0):
            self.feed("DRIVE_HEARTBEAT", state=self.drive_state, error_flags=0, watchdog_trips=0, fault_kind=0,
                      uptime=round((self.t_ns - self.drive_t0_ns) / 1e9, 2))
        for name, values in extra:
            self.feed(name, **values)
        if speed is not None:
            self.feed("DRIVE_ENCODER", position=0, speed_meas=speed, counter=k & 0xFFFF)
            self.feed("DRIVE_CURRENT", current=current, voltage_applied=0.0, counter=k & 0xFFFF, current_limited=0,
                      voltage_saturated=0)
        cmd = node.end(k, self.t_ns + 1_000_000, bus_lost)
        self._out([cmd])
        self._out(node.after(k, 0.0006))
        self._out(node.periodic(self.t_ns + 1_100_000, _NoTiming()))
        v = C.decode_frame(*cmd)[1]
        h = self.period_ns / 1e9
        self.io.plant.advance(self.v_applied, 0.0006)
        self.v_applied = v["voltage"] if v["enable"] else 0.0
        self.io.plant.advance(self.v_applied, h - 0.0006)
        self.t_ns += self.period_ns
        self.k += 1
        return v

    def skip_cycle(self) -> None:
        """A cycle the loop overran: no SYNC, no command; the drive holds its voltage."""
        self.io.plant.advance(self.v_applied, self.period_ns / 1e9)
        self.t_ns += self.period_ns
        self.k += 1

    def run_until(self, pred, limit: int, **kw) -> int:
        """Tick until ``pred(node)`` (at most ``limit`` ticks); the ticks taken."""
        for n in range(limit):
            if pred(self.node):
                return n
            self.tick(**kw)
        return limit


class _Hist:
    max_us = 0.0

    def percentile(self, q: float) -> float:
        return 0.0


class _NoTiming:
    """What periodic() reads of the shell's timing, all zero (the node's frames are what is tested)."""

    wake = exec = _Hist()
    overruns = missed_cycles = 0
