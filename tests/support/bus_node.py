"""A test's own bus node: plays the controller (SYNC master) or a CAN tool."""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field

import can

from smofc_common.frameio import NOT_DATA, FrameIO, message_flags

from smofc_protocol.addressing import BROADCAST, NODE_MASK, base_of, node_of
from smofc_protocol.protocol import Codec


#: a raw SocketCAN tap's receive buffer, bytes: ~16,000 frames (an skb's truesize is about
#: 1 KiB), 40 s of a three-axis stack's ~400 frames/s in the guest, where the tap shares two
#: emulated CPUs with four busy processes and the kernel default (~200 KiB) lasts ~0.5 s
RCVBUF = 16 << 20


_UNDECODED = object()  #: a recorded frame not decoded yet


@dataclass
class Sample:
    counter: int
    t: float  #: SYNC send time, test clock (monotonic, s)
    frames: dict = field(default_factory=dict)  #: message name -> decoded values


class BusNode:
    """Frames are recorded as they come and decoded when the test looks (``seen``,
    ``by_node``, ``stamps``, ``codec``), or when a wait needs one: a tap in the guest,
    where Python runs ~17x slower, must keep up with a stack it only partly reads."""

    def __init__(self, channel: str, interface: str = "localbus", raw: bool = False,
                 listen: tuple[int, ...] | None = None, names: tuple[str, ...] | None = None, **kw):
        """``raw``: read through the loops' own frame path (FrameIO: no can.Message per
        frame), for a tap that must keep up where Python is slow (the SocketCAN guest): on
        SocketCAN with a receive buffer of RCVBUF, and what the kernel still dropped for it
        counted in :attr:`dropped`; ``listen``: the nodes whose frames are decoded (default
        node 1), each recorded in ``by_node`` too; ``names``: only these messages are read
        (of every node: the bus's filters, which the local bus's senders apply too, so a
        tap is not sent what it does not look at)."""
        if names is not None:
            ids = Codec().ids
            kw["can_filters"] = [{"can_id": base_of(ids[n]), "can_mask": 0x7FF & ~NODE_MASK, "extended": False}
                                 for n in names]
        self.bus = can.Bus(interface=interface, channel=channel, **kw)
        self.io = FrameIO(self.bus, rcvbuf=RCVBUF) if raw else None
        self._codec = Codec(listen=listen)
        self._seen: dict[str, list] = defaultdict(list)
        #: (name, node) -> [(monotonic s, values)]; node 0: a broadcast
        self._by_node: dict[tuple[str, int], list] = defaultdict(list)
        #: the bus time of each frame in ``seen`` (its sender's stamp, CLOCK_REALTIME s)
        self._stamps: dict[str, list[float]] = defaultdict(list)
        #: frames read and not yet recorded: [monotonic s, stamp, id, flags, data, decoding]
        self._raw: list[list] = []
        self.window_dropped = 0  #: what the kernel dropped for us in the last :meth:`window`

    # what was seen, decoded on first look
    @property
    def seen(self) -> dict[str, list]:
        """name -> [(monotonic s, values)] of every frame decoded, in order."""
        self._flush()
        return self._seen

    @property
    def by_node(self) -> dict[tuple[str, int], list]:
        self._flush()
        return self._by_node

    @property
    def stamps(self) -> dict[str, list[float]]:
        self._flush()
        return self._stamps

    @property
    def codec(self) -> Codec:
        """The tap's codec, its counts up to every frame read."""
        self._flush()
        return self._codec

    @property
    def dropped(self) -> int:
        """Frames the kernel dropped because this tap read too slowly (SocketCAN raw only;
        0 elsewhere: the local bus counts a slow reader's overflow at its sender)."""
        sc = self.io.socketcan if self.io is not None else None
        return sc.rx_dropped if sc is not None else 0

    def close(self) -> None:
        self.bus.shutdown()

    def clear(self) -> None:
        """Forget what was seen (frames and their stamps). Frames read and not yet looked
        at go undecoded: decoding a few seconds of a three-axis stack's frames only to
        forget them (~25,000 at 4 s) kept a tap from reading for most of a second, and the
        local bus's senders dropped what it did not read meanwhile."""
        self._raw = []
        self._seen.clear()
        self._stamps.clear()
        self._by_node.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def send(self, name: str, **values) -> None:
        self.bus.send(self._codec.encode(name, **values))

    def pump(self, until: float) -> None:
        """Receive and record everything until monotonic time ``until``."""
        while (left := until - time.monotonic()) > 0:
            if self._read(left) is None:
                return

    def window(self, seconds: float, settle: float = 0.0) -> float:
        """Record a fresh window: what is queued is read and forgotten, then ``seconds`` of
        the bus are recorded, then ``settle`` s more (the answers to its last frames).
        Returns the window's end (monotonic s, as the recorded times); :attr:`window_dropped`
        is what the kernel dropped for this tap meanwhile."""
        self.drain()
        d0 = self.dropped  # the count rides on the next frame read: all before the window
        self.clear()
        end = time.monotonic() + seconds
        self.pump(end)
        self.pump(time.monotonic() + settle)
        self.window_dropped = self.dropped - d0
        return end

    def drain(self, limit: int = 1_000_000) -> int:
        """Read (and record) every frame already queued, so that a wait after it judges
        frames sent from now on, not those queued while this process was busy (a tool's
        run in the guest: ~20 s of the stack's frames). Returns how many."""
        n = 0
        while n < limit and self._read(0.0) is not None:
            n += 1
        return n

    def _read(self, timeout: float) -> list | None:
        """The next frame, recorded undecoded (None: none came within ``timeout`` s)."""
        if self.io is not None:
            end = time.monotonic() + timeout
            fr = self.io.recv(timeout)
            while fr is None and (left := end - time.monotonic()) > 0:
                fr = self.io.recv(left)  # a link error returns at once: wait the rest
            if fr is None:
                return None
            rec = [time.monotonic(), fr[0], fr[1], fr[2], fr[3], _UNDECODED]
        else:
            msg = self.bus.recv(timeout=timeout)
            if msg is None:
                return None
            rec = [time.monotonic(), msg.timestamp, msg.arbitration_id, message_flags(msg), bytes(msg.data),
                   _UNDECODED]
        self._raw.append(rec)
        return rec

    def _decode(self, rec: list):
        """A recorded frame's decoding (None: refused), decoded once."""
        if rec[5] is _UNDECODED:
            rec[5] = self._codec.decode_frame(rec[2], rec[4], rec[3])
        return rec[5]

    def _flush(self) -> None:
        """Decode and record, in order, every frame read so far."""
        raw, self._raw = self._raw, []
        for rec in raw:
            d = self._decode(rec)
            if d is not None:
                self._keep(d, rec[1], rec[2], rec[0])

    def _next_of(self, name: str, timeout: float):
        """The next frame read and, if it is a ``name``, its decoding (None: another
        message, or refused; those are recorded, not decoded), or False: none came."""
        rec = self._read(timeout)
        if rec is None:
            return False
        if rec[3] & NOT_DATA or self._codec.name_of(rec[2]) != name:
            return rec, None
        return rec, self._decode(rec)

    def _keep(self, d, stamp: float, aid: int, t: float | None = None) -> None:
        t = time.monotonic() if t is None else t
        self._seen[d[0]].append((t, d[1]))
        self._stamps[d[0]].append(stamp)
        node = node_of(aid) if self._codec.addressing[d[0]] != BROADCAST else 0
        self._by_node[(d[0], node)].append((t, d[1]))

    def _record(self, msg: can.Message):
        self._flush()  # in order after what was read before
        d = self._codec.decode(msg)
        if d is not None:
            self._keep(d, msg.timestamp, msg.arbitration_id)
        return d

    def wait_for(self, name: str, timeout: float, pred=lambda v: True, lag: float = 0.0):
        """The next ``name`` frame that satisfies ``pred`` within ``timeout`` s (None: none).
        ``lag``: how late this tap may read, s. The timeout is then the bus's, judged by the
        frames' stamps (their bus-entry times): a frame sent within ``timeout`` s of the
        call counts when it is read up to ``lag`` s later, and a frame sent after that ends
        the wait. A tap in the guest, beside the stack's real-time processes on two emulated
        CPUs, reads seconds behind the bus (a tool's run leaves it ~20 s of frames to read):
        what the test judges is when the stack sent, not when the tap got to it."""
        # the stamps' clock is CLOCK_REALTIME; without a lag the tap's own clock alone decides
        bus_deadline = time.time() + timeout if lag > 0.0 else math.inf
        deadline = time.monotonic() + timeout + max(lag, 0.0)
        while (left := deadline - time.monotonic()) > 0:
            got = self._next_of(name, left)
            if got is False:
                break
            rec, d = got
            if rec[1] > bus_deadline:
                break
            if d is not None and pred(d[1]):
                return d[1]
        return None

    def wait_all(self, name: str, nodes, timeout: float, pred=lambda v: True) -> set[int]:
        """Wait until a ``name`` frame of each of ``nodes`` has satisfied ``pred``; the nodes
        still missing (empty: all came)."""
        missing = set(nodes)
        for n in list(missing):  # what was already recorded counts
            if any(pred(v) for _t, v in self.by_node.get((name, n), ())):
                missing.discard(n)
        deadline = time.monotonic() + timeout
        per_node = self._codec.addressing[name] != BROADCAST
        while missing and (left := deadline - time.monotonic()) > 0:
            got = self._next_of(name, left)
            if got is False:
                continue
            rec, d = got
            if d is not None and pred(d[1]):
                missing.discard(node_of(rec[2]) if per_node else 0)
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
