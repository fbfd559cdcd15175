"""Drive several axes (smofc_daemon.daemon.axes.Axes) in exact time: one drive per node, no bus."""

from __future__ import annotations

from hw.config import DriveConfig
from hw.drive_io import DriveIO
from smofc_protocol.addressing import node_of
from smofc_protocol.protocol import Codec
from smofc_daemon.daemon.axes import Axes
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.node import ControllerNode
from tests.support.node_harness import _NoTiming


class _Drive:
    """One axis's drive played in exact time: its own plant and sensors, its node's IDs."""

    def __init__(self, node: int, cfg: DriveConfig):
        self.node = node
        self.codec = Codec(node=node)
        self.io = DriveIO(cfg)
        self.v_applied = 0.0
        self.v_next = 0.0
        self.state = 1  # ENABLED
        self.silent = False  # killed: no answers, no heartbeats
        self.offset_rpm = 0.0  # a sensor fault on speed_meas


class AxesHarness:
    """Ticks of :class:`Axes` with a drive per axis (2 ms apart): SYNC; each drive's heartbeat
    (10 Hz) and answers with the tick's counter; extra frames; the window closes 1 ms after
    the SYNC, the commands leave 0.6 ms after it and each drive applies its own."""

    def __init__(self, cfg: DaemonConfig, drive: DriveConfig | None = None):
        self.cfg = cfg
        self.nodes = [ControllerNode(c, node=n) for n, c in cfg.axis_configs()]
        self.axes = Axes(self.nodes, cfg.loop.stop_together)
        self.by_node = {nd.node_id: nd for nd in self.nodes}
        self.drives = {nd.node_id: _Drive(nd.node_id, drive or DriveConfig()) for nd in self.nodes}
        self.period_ns = self.nodes[0].period_ns
        self.t_ns = 1_000_000_000
        self.t0_ns = self.t_ns
        self.k = 0
        #: every frame the axes sent: (k, node of its ID, name, values)
        self.sent: list[tuple[int, int, str, dict]] = []
        self._tool = Codec()
        self._codecs = {n: dr.codec for n, dr in self.drives.items()}

    def feed(self, codec: Codec, name: str, to: int | None = None, **values) -> None:
        m = codec.encode(name, to=to, **values)
        self.axes.on_frame(m.arbitration_id, bytes(m.data), 0, self.t_ns)

    def _out(self, frames) -> None:
        for a, d in frames:
            got = self._codecs.get(node_of(a), self._tool).decode_frame(a, d)
            assert got is not None, hex(a)
            self.sent.append((self.k, node_of(a), got[0], got[1]))

    def tick(self, extra=(), duplicate: int | None = None) -> dict[int, dict]:
        """One tick; ``extra``: (node or 0 for all, name, values) frames from a tool;
        ``duplicate``: a second drive answers as this node too. Returns the commands by node."""
        k = self.k
        self._out([self.axes.begin(k)])
        for n, dr in self.drives.items():
            sm = dr.io.sample()
            if dr.silent:
                continue
            if k % 50 == 0:
                self.feed(dr.codec, "DRIVE_HEARTBEAT", state=dr.state, error_flags=0, watchdog_trips=0, fault_kind=0,
                          uptime=round((self.t_ns - self.t0_ns) / 1e9, 2))
            copies = 2 if duplicate == n else 1
            for _ in range(copies):
                self.feed(dr.codec, "DRIVE_ENCODER", position=0, speed_meas=sm.speed_meas + dr.offset_rpm,
                          counter=k & 0xFFFF)
                self.feed(dr.codec, "DRIVE_CURRENT", current=sm.current, voltage_applied=0.0, counter=k & 0xFFFF,
                          current_limited=0, voltage_saturated=0)
        for to, name, values in extra:
            self.feed(self._tool, name, to=to, **values)
        cmds = self.axes.end(k, self.t_ns + 1_000_000)
        self._out(cmds)
        out = {}
        for a, d in cmds:
            n = node_of(a)
            v = self.drives[n].codec.decode_frame(a, d)[1]
            out[n] = v
            self.drives[n].v_next = v["voltage"] if v["enable"] else 0.0
        self._out(self.axes.after(k, 0.0006))
        self._out(self.axes.periodic(self.t_ns + 1_100_000, _NoTiming()))
        h = self.period_ns / 1e9
        for dr in self.drives.values():
            dr.io.plant.advance(dr.v_applied, 0.0006)
            dr.v_applied = dr.v_next
            dr.io.plant.advance(dr.v_applied, h - 0.0006)
        self.t_ns += self.period_ns
        self.k += 1
        return out

    def run(self, n: int, **kw) -> None:
        for _ in range(n):
            self.tick(**kw)

    def states(self) -> dict[int, int]:
        return {n: nd.state for n, nd in self.by_node.items()}
