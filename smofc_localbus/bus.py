"""python-can interface ``localbus``: a vcan-like bus shared by processes on one host.

Semantics, chosen to match Linux vcan:

* every node on a channel receives every other node's frames; frames of one sender
  arrive in the order they were sent, frames of several senders read in one go are
  merged by send time;
* ``receive_own_messages`` is honoured; ``can_filters`` are honoured (in Python, by
  :class:`can.BusABC`); a frame's timestamp is the time it entered the bus
  (CLOCK_REALTIME), like SocketCAN's kernel receive stamps on vcan: it does not move
  when the receiving process is late to read it;
* nodes join and leave at any time; there is no broker: a channel is a directory
  under :func:`default_bus_dir`, created by the first node that opens it, and it
  outlives every node.

Why SOCK_SEQPACKET and a full mesh rather than datagrams or a broker: a broker
doubles the hops (two kernel crossings and a scheduler wake-up more per frame, which
alone breaks a 150 us p99 one-way budget here), and unbound AF_UNIX datagram
receivers are limited to ``net.unix.max_dgram_qlen`` frames (10 by default), which a
2 ms hiccup at 5,000 frames/s overflows. A connected SEQPACKET pair is limited by the
sender's socket buffer instead (raised to 1 MiB, about a thousand frames), keeps
message boundaries and tells the sender at once when the peer is gone.

Filters also act below the receiver's Python: a node publishes its ``can_filters`` next
to its socket (``<node>.flt``), and senders do not send it frames it would drop, so a
node is never woken for traffic it does not want (the counterpart of SocketCAN's kernel
filters). Receivers still filter in software as well.

Two APIs: python-can's (``send(Message)``, ``recv() -> Message``) and the raw one of the
real-time path (``send_frame(id, data)``, ``recv_frame() -> (time, id, flags, data)``,
see :mod:`smofc_common.frameio`), which builds no Message and runs no python-can
filter loop; both see the same frames in the same order.

A sender does not block by default (``timeout`` None or 0, which the control loop
uses): if a receiver's queue is full (a node that stopped reading) the frame is dropped
for that receiver only and counted in :attr:`LocalBus.tx_dropped`. With ``timeout`` > 0
the sender waits up to that long for room in each full receiver's queue before it drops
the frame there: the back-pressure a CAN transmitter sees on a busy bus, for senders
(test tools, the fuzzer) that must deliver every frame even to a receiver that is
seconds late. (python-can's own default, None = block forever, would let one stopped
node stall every sender on the channel, the control loop included.)
"""

from __future__ import annotations

import collections
import grp
import json
import os
import re
import secrets
import select
import socket
import struct
import time
from pathlib import Path
from typing import Any

import can
from can import BusABC, Message

from smofc_common.frameio import F_BRS as _F_BRS, F_ERR as _F_ERR, F_ESI as _F_ESI, F_EXT as _F_EXT
from smofc_common.frameio import F_FD as _F_FD, F_OWN as _F_OWN, F_RTR as _F_RTR, Frame, message_flags
from smofc_common.procs import pid_alive

#: Wire header: send time (CLOCK_REALTIME, s), arbitration id, flags, data length.
WIRE_HEADER = struct.Struct("<dIBB")
_HDR = WIRE_HEADER.size
_MAX_DATA = 64
_RECV_SIZE = WIRE_HEADER.size + _MAX_DATA + 1
_SNDBUF = 1 << 20
#: How often a sender re-reads the channel directory even if its mtime did not move:
#: directory mtimes are coarse (a jiffy), two joins within one tick look like one.
_RESCAN_S = 0.1
_STAT_S = 0.002
_SEND_FLAGS = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL
_CHANNEL_RE = re.compile(r"^[A-Za-z0-9_.-]{1,48}$")


def default_bus_dir() -> Path:
    """Directory that holds one sub-directory per channel.

    ``$SMOFC_BUS_DIR`` if set; ``/run/smofc-bus`` for root; else
    ``$XDG_RUNTIME_DIR/smofc-bus`` or ``/tmp/smofc-bus-<uid>``.
    """
    env = os.environ.get("SMOFC_BUS_DIR")
    if env:
        return Path(env)
    if os.geteuid() == 0 and os.path.isdir("/run"):
        return Path("/run/smofc-bus")
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg):
        return Path(xdg) / "smofc-bus"
    return Path(f"/tmp/smofc-bus-{os.geteuid()}")


def compile_filters(filters) -> tuple[frozenset[int], tuple[tuple[int, int, bool | None], ...]] | None:
    """python-can ``can_filters`` as (standard ids matched exactly, the other filters), or
    ``None`` for "everything". The semantics of :meth:`can.BusABC._matches_filters`; the
    usual filter (one standard id, mask 0x7FF, extended False) becomes a set lookup."""
    if not filters:
        return None
    exact, other = set(), []
    for f in filters:
        cid, mask, ext = int(f["can_id"]), int(f["can_mask"]), f.get("extended")
        if ext is False and mask & 0x7FF == 0x7FF and cid <= 0x7FF:
            exact.add(cid)
        else:
            other.append((cid, mask, ext))
    return frozenset(exact), tuple(other)


def matches(compiled, arb: int, ext: bool) -> bool:
    """Does a frame pass filters compiled by :func:`compile_filters`?"""
    if compiled is None:
        return True
    exact, other = compiled
    if not ext and arb in exact:
        return True
    for cid, mask, e in other:
        if (e is None or e == ext) and ((cid ^ arb) & mask) == 0:
            return True
    return False


def _make_private_dir(path: Path, gid: int | None) -> None:
    """Create ``path`` (and parents) as rwx for owner and group only."""
    if not path.is_dir():
        path.mkdir(mode=0o770, parents=True, exist_ok=True)
    st = path.stat()
    if st.st_uid == os.geteuid():
        if gid is not None and st.st_gid != gid:
            os.chown(path, -1, gid)
        if st.st_mode & 0o7777 != 0o770:
            os.chmod(path, 0o770)


class LocalBus(BusABC):
    """A node on a host-local CAN channel (see the module docstring)."""

    def __init__(
        self,
        channel: Any = "imdu",
        can_filters: Any = None,
        receive_own_messages: bool = False,
        bus_dir: str | os.PathLike | None = None,
        group: str | int | None = None,
        fd: bool = False,
        **kwargs: Any,
    ) -> None:
        channel = str(channel if channel is not None else "imdu")
        if not _CHANNEL_RE.match(channel):
            raise can.CanInitializationError(
                f"localbus: channel {channel!r} is not allowed (letters, digits, '_', '.', '-'; at most 48)"
            )
        gid = None
        if group is not None:
            gid = group if isinstance(group, int) else grp.getgrnam(group).gr_gid
        base = Path(bus_dir) if bus_dir else default_bus_dir()
        self._dir = base / channel
        _make_private_dir(base, gid)
        _make_private_dir(self._dir, gid)

        self.channel = channel
        self.channel_info = f"localbus channel {channel!r} in {self._dir}"
        self._receive_own = bool(receive_own_messages)
        self._fd_allowed = bool(fd)
        self._name = f"{os.getpid()}-{secrets.token_hex(4)}"
        self._path = self._dir / f"{self._name}.sock"

        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(str(self._path))
        os.chmod(self._path, 0o660)
        if gid is not None:
            os.chown(self._path, -1, gid)
        self._listener.listen(128)
        self._listener.setblocking(False)
        self._epoll = select.epoll()
        self._epoll.register(self._listener.fileno(), select.EPOLLIN)
        self._epfd = self._epoll.fileno()
        self._incoming: dict[int, socket.socket] = {}
        self._peers: dict[str, socket.socket] = {}
        #: each peer's published filters, compiled (None: it takes everything)
        self._peer_filters: dict[str, Any] = {}
        self._flt_path = self._dir / f"{self._name}.flt"
        self._rx: collections.deque[Frame] = collections.deque()
        self._rx_filter = compile_filters(can_filters)
        self._dir_mtime = -1
        self._next_scan = 0.0
        self._next_stat = 0.0
        self._rescan_now = True

        #: frames not delivered to some receiver because its queue was full
        self.tx_dropped = 0
        #: wire records that were not a frame (should stay 0)
        self.rx_malformed = 0
        #: frames not sent to a peer because its published filters reject them
        self.tx_filtered = 0

        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        # Connect to every node already there, so they learn of us on accept.
        self._scan_peers()

    # ------------------------------------------------------------------ peers
    def _scan_peers(self) -> None:
        now = time.monotonic()
        self._next_scan = now + _RESCAN_S
        self._rescan_now = False
        try:
            self._dir_mtime = os.stat(self._dir).st_mtime_ns
            names = {n[:-5] for n in os.listdir(self._dir) if n.endswith(".sock")}
        except FileNotFoundError:
            names = set()
        names.discard(self._name)
        for gone in [n for n in self._peers if n not in names]:
            self._drop_peer(gone)
        for name in names - self._peers.keys():
            self._connect_peer(name)
        for name in self._peers:
            self._peer_filters[name] = self._read_filters(name)

    def _read_filters(self, name: str):
        try:
            raw = json.loads((self._dir / f"{name}.flt").read_text())
            return compile_filters([{"can_id": int(f["can_id"]), "can_mask": int(f["can_mask"]),
                                     **({"extended": f["extended"]} if "extended" in f else {})} for f in raw])
        except (OSError, ValueError, KeyError, TypeError):
            return None  # no file (or a half-written one): send everything

    def _apply_filters(self, filters) -> None:
        """Filter what we receive; publish the filters so that senders can skip what we
        would drop."""
        self._rx_filter = compile_filters(filters)
        path = getattr(self, "_flt_path", None)
        if path is None:
            return
        if not filters:
            try:
                path.unlink()
            except FileNotFoundError:
                pass
            return
        tmp = path.with_suffix(".flt.tmp")
        tmp.write_text(json.dumps([{"can_id": f["can_id"], "can_mask": f["can_mask"],
                                    **({"extended": f["extended"]} if "extended" in f else {})} for f in filters]))
        os.replace(tmp, path)  # atomic, and it moves the directory's mtime: peers rescan

    def _connect_peer(self, name: str) -> None:
        path = self._dir / f"{name}.sock"
        s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            s.setsockopt(socket.SOL_SOCKET, 32, _SNDBUF)  # SO_SNDBUFFORCE: root may exceed wmem_max
        except OSError:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
        s.setblocking(False)
        try:
            s.connect(str(path))
        except (BlockingIOError, InterruptedError):
            s.close()  # listener backlog full: try again at the next scan
            return
        except ConnectionRefusedError:
            s.close()
            # Nobody listens: the node died without cleaning up. Remove its socket file
            # only when its process is really gone (the name starts with its pid).
            try:
                pid = int(name.split("-", 1)[0])
            except ValueError:
                return
            if not pid_alive(pid):
                for stale in (path, self._dir / f"{name}.flt"):
                    try:
                        stale.unlink()
                    except FileNotFoundError:
                        pass
            return
        except (FileNotFoundError, PermissionError, OSError):
            s.close()
            return
        s.shutdown(socket.SHUT_RD)  # outgoing only: the peer sends to us on its own link
        self._peers[name] = s

    def _drop_peer(self, name: str) -> None:
        self._peer_filters.pop(name, None)
        s = self._peers.pop(name, None)
        if s is not None:
            s.close()

    # ------------------------------------------------------------------- send
    def send(self, msg: Message, timeout: float | None = None) -> None:
        data = bytes(msg.data or b"")
        if len(data) > (_MAX_DATA if (msg.is_fd and self._fd_allowed) else 8):
            raise can.CanOperationError(f"localbus: {len(data)} data bytes do not fit a frame")
        if msg.is_fd and not self._fd_allowed:
            raise can.CanOperationError("localbus: CAN FD frame on a bus opened without fd=True")
        limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
        if not 0 <= msg.arbitration_id <= limit:
            raise can.CanOperationError(f"localbus: arbitration id {msg.arbitration_id:#x} out of range")
        flags = message_flags(msg)
        dlc = len(data) if not msg.is_remote_frame else (msg.dlc or 0)
        self._send_wire(WIRE_HEADER.pack(time.time(), msg.arbitration_id, flags, dlc) + data, msg.arbitration_id,
                        bool(msg.is_extended_id), timeout)

    def send_frame(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """A standard (11-bit) data frame of at most 8 bytes: the real-time path's send."""
        if not 0 <= arbitration_id <= 0x7FF or len(data) > 8:
            raise can.CanOperationError(f"localbus: not a standard frame: id {arbitration_id:#x}, {len(data)} bytes")
        self._send_wire(WIRE_HEADER.pack(time.time(), arbitration_id, 0, len(data)) + data, arbitration_id, False,
                        timeout)

    def _send_wire(self, wire: bytes, arb: int, ext: bool, timeout: float | None) -> None:
        now = time.monotonic()
        if self._rescan_now or now >= self._next_scan:
            self._scan_peers()
        elif now >= self._next_stat:
            # A directory stat (~1 us) at most every few ms: joins show within one
            # control period without paying for a stat on every frame.
            self._next_stat = now + _STAT_S
            try:
                if os.stat(self._dir).st_mtime_ns != self._dir_mtime:
                    self._scan_peers()
            except FileNotFoundError:
                pass
        dead = None
        pf = self._peer_filters
        for name, s in self._peers.items():
            flt = pf.get(name)
            if flt is not None and not ((not ext and arb in flt[0]) or (flt[1] and matches(flt, arb, ext))):
                self.tx_filtered += 1
                continue
            try:
                # nested: an OSError of the waiting retry (the peer went away meanwhile)
                # must reach the dead-peer handler below, which a sibling except would not
                try:
                    s.send(wire, _SEND_FLAGS)
                except BlockingIOError:
                    if not (timeout and timeout > 0 and self._send_waiting(s, wire, timeout)):
                        self.tx_dropped += 1
            except OSError:
                dead = dead or []
                dead.append(name)
        if dead:
            for name in dead:
                self._drop_peer(name)
        if self._receive_own:
            fr = self._parse(wire)
            if fr is not None:
                self._rx.append((fr[0], fr[1], fr[2] | _F_OWN, fr[3]))

    @staticmethod
    def _send_waiting(s: socket.socket, wire: bytes, timeout: float) -> bool:
        """Retry one peer's full queue until it takes ``wire`` or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        p = select.poll()
        p.register(s, select.POLLOUT)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            p.poll(max(1, int(left * 1000)))
            try:
                s.send(wire, _SEND_FLAGS)
                return True
            except (BlockingIOError, InterruptedError):
                continue

    # ---------------------------------------------------------------- receive
    @staticmethod
    def _parse(wire: bytes) -> Frame | None:
        """A wire record as (time, id, flags, data), or None if it is not a frame."""
        if len(wire) < _HDR:
            return None
        ts, arb, flags, dlc = WIRE_HEADER.unpack_from(wire)
        data = wire[_HDR:]
        if flags & _F_RTR:
            # a remote frame carries no data, only the length it asks for (in flags >> 8)
            return (ts, arb, flags | (dlc << 8), data) if not data else None
        if len(data) != dlc or len(data) > _MAX_DATA:
            return None
        return ts, arb, flags, data

    def _to_message(self, frame: Frame) -> Message:
        ts, arb, flags, data = frame
        remote = bool(flags & _F_RTR)
        return Message(
            timestamp=ts,
            arbitration_id=arb,
            is_extended_id=bool(flags & _F_EXT),
            is_remote_frame=remote,
            is_error_frame=bool(flags & _F_ERR),
            is_fd=bool(flags & _F_FD),
            bitrate_switch=bool(flags & _F_BRS),
            error_state_indicator=bool(flags & _F_ESI),
            dlc=(flags >> 8) if remote else len(data),
            data=data,
            channel=self.channel,
            is_rx=not flags & _F_OWN,
        )

    def _accept_all(self) -> None:
        while True:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            self._incoming[conn.fileno()] = conn
            self._epoll.register(conn.fileno(), select.EPOLLIN | select.EPOLLRDHUP)
            # A node that connects to us is new: connect back at our next send.
            self._rescan_now = True

    def _close_incoming(self, fd: int) -> None:
        conn = self._incoming.pop(fd, None)
        if conn is not None:
            try:
                self._epoll.unregister(fd)
            except (OSError, ValueError):
                pass
            conn.close()

    def _pump(self, timeout: float | None) -> None:
        """Move what the kernel holds into ``self._rx``, waiting at most ``timeout`` s."""
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        lfd = self._listener.fileno()
        while not self._rx:
            wait = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            try:
                if wait:
                    # epoll_wait counts in whole milliseconds (1.3 ms becomes 2): wait
                    # with select's microsecond timeout on the epoll descriptor instead.
                    select.select((self._epfd,), (), (), wait)
                    events = self._epoll.poll(0)
                else:
                    events = self._epoll.poll(-1 if wait is None else 0)
            except InterruptedError:
                events = []
            batch: list[tuple[float, int, bytes]] | None = None
            rx = self._rx
            for fd, ev in events:
                if fd == lfd:
                    self._accept_all()
                    continue
                conn = self._incoming.get(fd)
                if conn is None:
                    continue
                got = 0
                while True:
                    try:
                        wire = conn.recv(_RECV_SIZE)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        wire = b""
                    if not wire:
                        self._close_incoming(fd)
                        break
                    got += 1
                    if batch is None and len(events) == 1:
                        # one link ready (the usual case): its frames are in send order already
                        fr = self._parse(wire)
                        if fr is None:
                            self.rx_malformed += 1
                        else:
                            rx.append(fr)
                        continue
                    if len(wire) < _HDR:
                        self.rx_malformed += 1
                        continue
                    if batch is None:
                        batch = []
                    batch.append((WIRE_HEADER.unpack_from(wire)[0], len(batch), wire))
                if not got and ev & (select.EPOLLHUP | select.EPOLLRDHUP | select.EPOLLERR):
                    self._close_incoming(fd)
            if batch:
                batch.sort()  # frames of several senders read in one go: merged by send time
                for _ts, _n, wire in batch:
                    fr = self._parse(wire)
                    if fr is None:
                        self.rx_malformed += 1
                    else:
                        rx.append(fr)
            if deadline is not None and time.monotonic() >= deadline:
                return

    def recv_frame(self, timeout: float | None = None) -> Frame | None:
        """The next frame that passes our filters, as (time, id, flags, data), waiting at
        most ``timeout`` s (None: forever); the real-time path's receive."""
        rx = self._rx
        flt = self._rx_filter
        deadline = None if timeout is None or timeout <= 0 else time.monotonic() + timeout
        while True:
            if not rx:
                if deadline is None:
                    self._pump(timeout if timeout is None else 0.0)
                else:
                    left = deadline - time.monotonic()
                    self._pump(left if left > 0 else 0.0)
            while rx:
                fr = rx.popleft()
                if flt is None or matches(flt, fr[1], bool(fr[2] & _F_EXT)):
                    return fr
            if timeout is not None and (deadline is None or time.monotonic() >= deadline):
                return None

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        fr = self.recv_frame(timeout)
        if fr is None:
            return None, True
        return self._to_message(fr), True

    def fileno(self) -> int:
        """The epoll descriptor: readable when any link has frames."""
        return self._epoll.fileno()

    @property
    def peer_count(self) -> int:
        """Nodes this node currently sends to."""
        return len(self._peers)

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        for name in list(self._peers):
            self._drop_peer(name)
        for fd in list(self._incoming):
            self._close_incoming(fd)
        try:
            self._epoll.close()
        except OSError:
            pass
        self._listener.close()
        for own in (self._path, self._flt_path):
            try:
                own.unlink()
            except FileNotFoundError:
                pass

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        base = default_bus_dir()
        try:
            names = sorted(p.name for p in base.iterdir() if p.is_dir())
        except OSError:
            return []
        return [{"interface": "localbus", "channel": n} for n in names]

