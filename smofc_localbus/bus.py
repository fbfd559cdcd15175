"""python-can interface ``localbus``: a vcan-like bus shared by processes on one host.

Semantics, chosen to match Linux vcan:

* every node on a channel receives every other node's frames; frames of one sender
  arrive in the order they were sent, frames of several senders read in one go are
  merged by send time;
* ``receive_own_messages`` is honoured; ``can_filters`` are honoured (in Python, by
  :class:`can.BusABC`); error frames pass every id filter and reach every node unless
  it was opened with ``ignore_rx_error_frames=True`` (SocketCAN's error mask is apart
  from its id filters, and python-can's SocketCAN bus asks for every error class);
  a frame's timestamp is the time it entered the bus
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
#: frames a sender may put in one record (send_frames)
_MAX_BATCH = 8
_RECV_SIZE = _MAX_BATCH * (WIRE_HEADER.size + _MAX_DATA) + 1
_SNDBUF = 1 << 20
#: Membership (who is on the channel, their filters) is the channel directory. A sender
#: looks at the directory's mtime (fstat of an open descriptor: no path walk) at most every
#: _STAT_S, and reads the directory only when it moved, or when a node connected to us.
#: Directory mtimes are coarse (a jiffy): a change is looked at again _FOLLOWUP_S later,
#: so that two changes within one jiffy are both seen. A full re-read every _RESCAN_S,
#: after the frame has gone out, is the safety net.
_STAT_S = 0.01
_FOLLOWUP_S = 0.02
_RESCAN_S = 2.0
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


def _recv_record(conn: socket.socket) -> bytes | None:
    """One record from a link: None if there is none now, b"" if the link is closed."""
    try:
        return conn.recv(_RECV_SIZE)
    except (BlockingIOError, InterruptedError):
        return None
    except OSError:
        return b""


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
        ignore_rx_error_frames: bool = False,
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
        self._rx_errors = not ignore_rx_error_frames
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
        #: (id, extended) -> (the peers to send it to, how many filter it): see _route
        self._routes: dict[tuple[int, bool], tuple[list, int]] = {}
        self._flt_path = self._dir / f"{self._name}.flt"
        self._rx: collections.deque[Frame] = collections.deque()
        self._rx_filter = compile_filters(can_filters)
        self._dir_mtime = -1
        self._dir_fd = os.open(self._dir, os.O_RDONLY | os.O_DIRECTORY)
        self._next_scan = 0.0  #: the safety net's next full re-read
        self._followup = 0.0  #: a re-read due after a change (0: none)
        self._next_stat = 0.0
        self._rescan_now = True
        self._owner_maintains = False  #: see maintain()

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
            mtime = os.fstat(self._dir_fd).st_mtime_ns
            if mtime != self._dir_mtime:
                self._followup = now + _FOLLOWUP_S  # the same jiffy may hold another change
            elif self._followup and now >= self._followup:
                self._followup = 0.0
            self._dir_mtime = mtime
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
        self._routes.clear()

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
        self._routes.clear()

    def _drop_peer(self, name: str) -> None:
        self._routes.clear()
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
                        bool(msg.is_extended_id), timeout, error=bool(msg.is_error_frame))

    def send_frame(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """A standard (11-bit) data frame of at most 8 bytes: the real-time path's send."""
        if not 0 <= arbitration_id <= 0x7FF or len(data) > 8:
            raise can.CanOperationError(f"localbus: not a standard frame: id {arbitration_id:#x}, {len(data)} bytes")
        self._send_wire(WIRE_HEADER.pack(time.time(), arbitration_id, 0, len(data)) + data, arbitration_id, False,
                        timeout)

    def send_frames(self, frames: list[tuple[int, bytes]], timeout: float | None = None) -> None:
        """Standard data frames sent as one record per receiver (at most 8): in order,
        each with the same bus time, and a receiver is woken once for all of them (a
        drive's two answers to a SYNC). A receiver's filters pick its frames as for
        single ones."""
        if len(frames) > _MAX_BATCH:
            for i in range(0, len(frames), _MAX_BATCH):
                self.send_frames(frames[i:i + _MAX_BATCH], timeout)
            return
        ts = time.time()
        wires = []
        for arb, data in frames:
            if not 0 <= arb <= 0x7FF or len(data) > 8:
                raise can.CanOperationError(f"localbus: not a standard frame: id {arb:#x}, {len(data)} bytes")
            wires.append((arb, WIRE_HEADER.pack(ts, arb, 0, len(data)) + data))
        now = time.monotonic()
        self._membership_in_send(now)
        per_peer: dict[str, tuple[socket.socket, list[bytes]]] = {}
        for arb, wire in wires:
            for name, s in self._receivers(arb, False):
                entry = per_peer.get(name)
                if entry is None:
                    per_peer[name] = (s, [wire])
                else:
                    entry[1].append(wire)
        dead = None
        for name, (s, ws) in per_peer.items():
            if not self._put(s, ws[0] if len(ws) == 1 else b"".join(ws), len(ws), timeout):
                dead = dead or []
                dead.append(name)
        self._after_send(dead, [w for _arb, w in wires], now)

    def _membership_in_send(self, now: float) -> None:
        """A node that does not maintain() has joins and leaves taken in its sends."""
        if not self._owner_maintains:
            if self._rescan_now or (self._followup and now >= self._followup) or self._dir_changed(now):
                self._scan_peers()

    def _put(self, s: socket.socket, rec: bytes, frames: int, timeout: float | None) -> bool:
        """One record to one peer; a full peer loses it (counted) unless ``timeout`` > 0
        lets us wait for room. False if the peer is gone."""
        try:
            # nested: an OSError of the waiting retry (the peer went away meanwhile)
            # must reach the dead-peer handler below, which a sibling except would not
            try:
                s.send(rec, _SEND_FLAGS)
            except BlockingIOError:
                if not (timeout and timeout > 0 and self._send_waiting(s, rec, timeout)):
                    self.tx_dropped += frames
        except OSError:
            return False
        return True

    def _after_send(self, dead: list[str] | None, wires, now: float) -> None:
        """Drop the peers found gone, loop our own frames back if asked, and (a node that
        does not maintain()) the periodic membership scan."""
        if dead:
            for name in dead:
                self._drop_peer(name)
        if self._receive_own:
            for wire in wires:
                for fr in self._parse(wire) or ():
                    self._rx.append((fr[0], fr[1], fr[2] | _F_OWN, fr[3]))
        if now >= self._next_scan and not self._owner_maintains:
            self._scan_peers()

    def maintain(self) -> None:
        """Membership work (who joined or left, their filters) now, at a moment the caller
        chooses. A node that calls it (the real-time loops, after each tick's writes)
        never has that work done inside a send: a join then costs no tick its timing; the
        newcomer gets frames from the next maintain() on. Nodes that never call it (tools)
        have it done in their sends, as before."""
        self._owner_maintains = True
        now = time.monotonic()
        if (self._rescan_now or (self._followup and now >= self._followup) or now >= self._next_scan
                or self._dir_changed(now)):
            self._scan_peers()

    def _dir_changed(self, now: float) -> bool:
        if now < self._next_stat:
            return False
        self._next_stat = now + _STAT_S
        return os.fstat(self._dir_fd).st_mtime_ns != self._dir_mtime

    def _send_wire(self, wire: bytes, arb: int, ext: bool, timeout: float | None, error: bool = False) -> None:
        now = time.monotonic()
        self._membership_in_send(now)
        dead = None
        # an error frame's id is its error classes: no id filter applies to it
        for name, s in (list(self._peers.items()) if error else self._receivers(arb, ext)):
            if not self._put(s, wire, 1, timeout):
                dead = dead or []
                dead.append(name)
        # then the safety-net scan, after the frame is out
        self._after_send(dead, (wire,), now)

    def _receivers(self, arb: int, ext: bool) -> list[tuple[str, socket.socket]]:
        """The peers whose filters take this ID (cached); the others are counted as spared."""
        route = self._routes.get((arb, ext))
        if route is None:
            route = self._route(arb, ext)
        socks, skipped = route
        if skipped:
            self.tx_filtered += skipped
        return socks

    def _route(self, arb: int, ext: bool) -> tuple[list[tuple[str, socket.socket]], int]:
        """The peers whose published filters take frame id ``arb`` (and how many do not),
        kept until the membership or a filter changes."""
        socks, skipped = [], 0
        for name, s in self._peers.items():
            flt = self._peer_filters.get(name)
            if flt is None or matches(flt, arb, ext):
                socks.append((name, s))
            else:
                skipped += 1
        self._routes[(arb, ext)] = (socks, skipped)
        return socks, skipped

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
    def _parse(wire: bytes) -> list[Frame] | None:
        """The frames of a wire record as (time, id, flags, data): one, or the several a
        sender batched (send_frames); None if the record is not made of whole frames."""
        n = len(wire)
        if n < _HDR:
            return None
        ts, arb, flags, dlc = WIRE_HEADER.unpack_from(wire)
        if not flags & _F_RTR and n == _HDR + dlc and dlc <= _MAX_DATA:
            return [(ts, arb, flags, wire[_HDR:])]  # one frame: the usual record
        out = []
        off = 0
        while off < n:
            if n - off < _HDR:
                return None
            ts, arb, flags, dlc = WIRE_HEADER.unpack_from(wire, off)
            if flags & _F_RTR:
                # a remote frame carries no data, only the length it asks for (in flags >> 8)
                out.append((ts, arb, flags | (dlc << 8), b""))
                off += _HDR
                continue
            end = off + _HDR + dlc
            if dlc > _MAX_DATA or end > n:
                return None
            out.append((ts, arb, flags, wire[off + _HDR:end]))
            off = end
        return out

    def _take(self, wire: bytes) -> bool:
        """A record's frames into ``self._rx``; a malformed record is counted, dropped."""
        frs = self._parse(wire)
        if frs is None:
            self.rx_malformed += 1
            return False
        if len(frs) == 1:
            self._rx.append(frs[0])
        else:
            self._rx.extend(frs)
        return True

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

    def _wait(self, deadline: float | None) -> list[tuple[int, int]]:
        """Ready links, waiting until ``deadline`` (monotonic s; None: forever).

        epoll_wait counts in whole milliseconds and rounds a timeout up (1.3 ms becomes
        2): the whole milliseconds are waited for in epoll (a frame ends the wait at once,
        one system call), the sub-millisecond rest with select's microsecond timeout on
        the epoll descriptor."""
        try:
            if deadline is None:
                return self._epoll.poll(-1)
            left = deadline - time.monotonic()
            if left >= 0.001:
                # n ms at most: (n - 0.5) ms, which epoll rounds up to n
                return self._epoll.poll((int(left * 1000) - 0.5) / 1000)
            if left > 0:
                select.select((self._epfd,), (), (), left)
            return self._epoll.poll(0)
        except InterruptedError:
            return []

    def _pump(self, deadline: float | None) -> bool:
        """One wait (until ``deadline``, monotonic s; None: forever; 0.0: not at all) and
        what the kernel holds into ``self._rx``. False once the deadline has passed with
        nothing read."""
        lfd = self._listener.fileno()
        rx = self._rx
        if deadline == 0.0:
            try:
                events = self._epoll.poll(0)
            except InterruptedError:
                events = []
        else:
            events = self._wait(deadline)
        if len(events) == 1 and events[0][0] != lfd:
            # One link ready (the usual case): one record, no drain to EAGAIN (a system
            # call and an exception per wake-up); the next call reads on.
            fd, ev = events[0]
            conn = self._incoming.get(fd)
            if conn is not None:
                wire = _recv_record(conn)
                if wire:
                    self._take(wire)
                elif wire is not None or ev & (select.EPOLLHUP | select.EPOLLRDHUP | select.EPOLLERR):
                    self._close_incoming(fd)
        elif events:
            self._read_all(events, lfd)
        if rx or deadline is None:
            return True
        return deadline != 0.0 and time.monotonic() < deadline

    def _read_all(self, events: list[tuple[int, int]], lfd: int) -> None:
        """Drain every ready link; frames of several senders read in one go are merged by
        send time."""
        batch: list[tuple[float, int, bytes]] = []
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
                if len(wire) < _HDR:
                    self.rx_malformed += 1
                    continue
                batch.append((WIRE_HEADER.unpack_from(wire)[0], len(batch), wire))
            if not got and ev & (select.EPOLLHUP | select.EPOLLRDHUP | select.EPOLLERR):
                self._close_incoming(fd)
        batch.sort()
        for _ts, _n, wire in batch:
            self._take(wire)

    def recv_frame(self, timeout: float | None = None) -> Frame | None:
        """The next frame that passes our filters, as (time, id, flags, data), waiting at
        most ``timeout`` s (None: forever); the real-time path's receive."""
        rx = self._rx
        flt = self._rx_filter
        deadline = None if timeout is None else (0.0 if timeout <= 0 else time.monotonic() + timeout)
        while True:
            while rx:
                fr = rx.popleft()
                if fr[2] & _F_ERR:
                    if self._rx_errors:
                        return fr
                    continue
                if flt is None or (not fr[2] & _F_EXT and fr[1] in flt[0]) or (flt[1] and matches(
                        flt, fr[1], bool(fr[2] & _F_EXT))):
                    return fr
            if not self._pump(deadline):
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
        try:
            os.close(self._dir_fd)
        except OSError:
            pass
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

