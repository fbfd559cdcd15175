"""A test's own bus node: plays the controller (SYNC master) or a CAN tool."""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import can

from smofc_common.frameio import FrameIO

from smofc_protocol.addressing import BROADCAST, node_of
from smofc_protocol.protocol import Codec


@dataclass
class Sample:
    counter: int
    t: float  #: SYNC send time, test clock (monotonic, s)
    frames: dict = field(default_factory=dict)  #: message name -> decoded values


class BusNode:
    def __init__(self, channel: str, interface: str = "localbus", raw: bool = False,
                 listen: tuple[int, ...] | None = None, **kw):
        """``raw``: read through the loops' own frame path (FrameIO: no can.Message per
        frame), for a tap that must keep up where Python is slow (the SocketCAN guest);
        ``listen``: the nodes whose frames are decoded (default node 1), each recorded in
        ``by_node`` too."""
        self.bus = can.Bus(interface=interface, channel=channel, **kw)
        self.io = FrameIO(self.bus) if raw else None
        self.codec = Codec(listen=listen)
        self.seen: dict[str, list] = defaultdict(list)
        #: (name, node) -> [(monotonic s, values)]; node 0: a broadcast
        self.by_node: dict[tuple[str, int], list] = defaultdict(list)
        #: the bus time of each frame in ``seen`` (its sender's stamp, CLOCK_REALTIME s)
        self.stamps: dict[str, list[float]] = defaultdict(list)

    def close(self) -> None:
        self.bus.shutdown()

    def clear(self) -> None:
        """Forget what was seen (frames and their stamps)."""
        self.seen.clear()
        self.stamps.clear()
        self.by_node.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def send(self, name: str, **values) -> None:
        self.bus.send(self.codec.encode(name, **values))

    def pump(self, until: float) -> None:
        """Receive and record everything until monotonic time ``until``."""
        while (left := until - time.monotonic()) > 0:
            if self._next(left) is False:
                return

    def drain(self, limit: int = 1_000_000) -> int:
        """Read (and record) every frame already queued, so that a wait after it judges
        frames sent from now on, not those queued while this process was busy (a tool's
        run in the guest: ~20 s of the stack's frames). Returns how many."""
        n = 0
        while n < limit and self._next(0.0) is not False:
            n += 1
        return n

    def _next(self, timeout: float):
        """The next frame recorded: its decoding, None (refused), False (none came)."""
        if self.io is not None:
            end = time.monotonic() + timeout
            fr = self.io.recv(timeout)
            while fr is None and (left := end - time.monotonic()) > 0:
                fr = self.io.recv(left)  # a link error returns at once: wait the rest
            if fr is None:
                return False
            d = self.codec.decode_frame(fr[1], fr[3], fr[2])
            stamp, aid = fr[0], fr[1]
        else:
            msg = self.bus.recv(timeout=timeout)
            if msg is None:
                return False
            d = self.codec.decode(msg)
            stamp, aid = msg.timestamp, msg.arbitration_id
        if d is not None:
            self._keep(d, stamp, aid)
        return d

    def _keep(self, d, stamp: float, aid: int) -> None:
        t = time.monotonic()
        self.seen[d[0]].append((t, d[1]))
        self.stamps[d[0]].append(stamp)
        node = node_of(aid) if self.codec.addressing[d[0]] != BROADCAST else 0
        self.by_node[(d[0], node)].append((t, d[1]))

    def _record(self, msg: can.Message):
        d = self.codec.decode(msg)
        if d is not None:
            self._keep(d, msg.timestamp, msg.arbitration_id)
        return d

    def wait_for(self, name: str, timeout: float, pred=lambda v: True):
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            d = self._next(left)
            if d is False:
                break
            if d is not None and d[0] == name and pred(d[1]):
                return d[1]
        return None

    def wait_all(self, name: str, nodes, timeout: float, pred=lambda v: True) -> set[int]:
        """Wait until a ``name`` frame of each of ``nodes`` has satisfied ``pred``; the nodes
        still missing (empty: all came)."""
        missing = set(nodes)
        deadline = time.monotonic() + timeout
        while missing and (left := deadline - time.monotonic()) > 0:
            self._next(left)
            for n in list(missing):
                if any(pred(v) for _t, v in self.by_node.get((name, n), ())):
                    missing.discard(n)
        return missing

    def run_sync(self, duration: float, voltage=lambda k, s: 0.0, period: float = 0.002,
                 enable: int = 1, send_cmd=lambda k: True, counter0: int = 0) -> list[Sample]:
        """Be the SYNC master for ``duration`` s: SYNC, wait for the answers, VOLTAGE_CMD."""
        import gc

        gc_was = gc.isenabled()
        gc.disable()  # a full collection in the test process would look like a dead controller
        try:
            return self._run_sync(duration, voltage, period, enable, send_cmd, counter0)
        finally:
            if gc_was:
                gc.enable()

    def _run_sync(self, duration, voltage, period, enable, send_cmd, counter0) -> list[Sample]:
        samples: list[Sample] = []
        t_next = time.monotonic()
        n = int(round(duration / period))
        for k in range(n):
            counter = (counter0 + k) & 0xFFFF
            now = time.monotonic()
            if t_next > now:
                time.sleep(t_next - now)
            s = Sample(counter, time.monotonic())
            self.send("SYNC", counter=counter)
            deadline = t_next + 0.8 * period
            while (left := deadline - time.monotonic()) > 0 and not (
                "DRIVE_ENCODER" in s.frames and "DRIVE_CURRENT" in s.frames and "DRIVE_TRUTH" in s.frames
            ):
                msg = self.bus.recv(timeout=left)
                if msg is None:
                    break
                d = self._record(msg)
                if d is not None and d[1].get("counter") == counter and d[0].startswith("DRIVE_"):
                    s.frames[d[0]] = d[1]
            samples.append(s)
            if send_cmd(k):
                self.send("VOLTAGE_CMD", voltage=voltage(k, s), counter=counter, enable=enable)
            # Never faster than one SYNC a period, even after a stall of ours: the
            # watchdog test counts SYNCs.
            t_next = max(t_next + period, time.monotonic())
        return samples
