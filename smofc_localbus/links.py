"""The local bus's links: one node's sockets, its peers and the frames it moves.

:class:`Links` is everything :class:`smofc_localbus.bus.LocalBus` does on the real-time
path (``send_frame``, ``send_frames``, ``recv_frame``, ``maintain``) and the membership
behind it, in a class of its own so that it can be compiled (``smofc_common/compiled.py``:
python-can's ``BusABC``, which the bus must be, cannot be a base of a compiled class). The
semantics are the bus's, in its module docstring; the bus holds one of these and hands
it to :class:`smofc_common.frameio.FrameIO` as its raw path.
"""

from __future__ import annotations

import collections
import json
import os
import select
import socket
import struct
import time
from pathlib import Path
from typing import Any, Final

import can

from smofc_common.frameio import F_ERR as _F_ERR, F_EXT as _F_EXT, F_OWN as _F_OWN, F_RTR as _F_RTR
from smofc_common.procs import pid_alive

Frame = tuple[float, int, int, bytes]
#: filters compiled by :func:`compile_filters`: (standard ids matched exactly, the others as
#: (id, mask, extended or None)), or None for "everything"
Compiled = tuple[frozenset[int], tuple[tuple[int, int, "bool | None"], ...]] | None
Peer = tuple[str, socket.socket]

#: Wire header: send time (CLOCK_REALTIME, s), arbitration id, flags, data length.
WIRE_HEADER: Final = struct.Struct("<dIBB")
_HDR: Final = 14  #: WIRE_HEADER.size, as a C constant of the compiled module (checked below)
#: data bytes a frame may carry (CAN FD's 64; classic frames 8)
MAX_DATA: Final = 64
#: frames a sender may put in one record (send_frames)
_MAX_BATCH: Final = 8
_RECV_SIZE: Final = _MAX_BATCH * (_HDR + MAX_DATA) + 1
_SNDBUF: Final = 1 << 20
#: Membership (who is on the channel, their filters) is the channel directory. A sender
#: looks at the directory's mtime (fstat of an open descriptor: no path walk) at most every
#: _STAT_S, and reads the directory only when it moved, or when a node connected to us.
#: Directory mtimes are coarse (a jiffy): a change is looked at again _FOLLOWUP_S later,
#: so that two changes within one jiffy are both seen. A full re-read every _RESCAN_S,
#: after the frame has gone out, is the safety net.
_STAT_S: Final = 0.01
_FOLLOWUP_S: Final = 0.02
_RESCAN_S: Final = 2.0
_SEND_FLAGS: Final = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL
_HANGUP: Final = select.EPOLLHUP | select.EPOLLRDHUP | select.EPOLLERR
if WIRE_HEADER.size != _HDR:
    raise ImportError(f"localbus: wire header is {WIRE_HEADER.size} bytes, _HDR says {_HDR}")


def compile_filters(filters: Any) -> Compiled:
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


def matches(compiled: Compiled, arb: int, ext: bool) -> bool:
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



def _recv_record(conn: socket.socket) -> bytes | None:
    """One record from a link: None if there is none now, b"" if the link is closed."""
    try:
        return conn.recv(_RECV_SIZE)
    except (BlockingIOError, InterruptedError):
        return None
    except OSError:
        return b""



class Links:
    """One node's links on a channel directory: a listener the others connect to, one
    outgoing connection to each of them, the frames read and not yet taken."""

    def __init__(self, channel_dir: Path, name: str, can_filters: Any, receive_own: bool,
                 rx_errors: bool, gid: int | None) -> None:
        self._dir = channel_dir
        self._name = name
        self._path = channel_dir / f"{name}.sock"
        self._receive_own = receive_own
        self._rx_errors = rx_errors
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(str(self._path))
        os.chmod(self._path, 0o660)
        if gid is not None:
            os.chown(self._path, -1, gid)
        self._listener.listen(128)
        self._listener.setblocking(False)
        self._lfd = self._listener.fileno()
        self._epoll = select.epoll()
        self._epoll.register(self._lfd, select.EPOLLIN)
        self._epfd = self._epoll.fileno()
        self._incoming: dict[int, socket.socket] = {}
        self._peers: dict[str, socket.socket] = {}
        #: each peer's published filters, compiled (None: it takes everything)
        self._peer_filters: dict[str, Compiled] = {}
        #: (id, extended) -> (the peers to send it to, how many filter it): see _route
        self._routes: dict[tuple[int, bool], tuple[list[Peer], int]] = {}
        self._flt_path = channel_dir / f"{name}.flt"
        self._rx: collections.deque[Frame] = collections.deque()
        self._rx_filter: Compiled = compile_filters(can_filters)
        self._dir_mtime = -1
        self._dir_fd = os.open(channel_dir, os.O_RDONLY | os.O_DIRECTORY)
        self._next_scan = 0.0  #: the safety net's next full re-read
        self._followup = 0.0  #: a re-read due after a change (0: none)
        self._next_stat = 0.0
        self._rescan_now = True
        self._owner_maintains = False  #: see maintain()
        self._closed = False

        #: frames not delivered to some receiver because its queue was full
        self.tx_dropped = 0
        #: wire records that were not a frame (should stay 0)
        self.rx_malformed = 0
        #: frames not sent to a peer because its published filters reject them
        self.tx_filtered = 0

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

    def _read_filters(self, name: str) -> Compiled:
        try:
            raw = json.loads((self._dir / f"{name}.flt").read_text())
            return compile_filters([{"can_id": int(f["can_id"]), "can_mask": int(f["can_mask"]),
                                     **({"extended": f["extended"]} if "extended" in f else {})} for f in raw])
        except (OSError, ValueError, KeyError, TypeError):
            return None  # no file (or a half-written one): send everything

    def apply_filters(self, filters: Any) -> None:
        """Filter what we receive; publish the filters so that senders can skip what we
        would drop."""
        self._rx_filter = compile_filters(filters)
        path = self._flt_path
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
    def send_frame(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """A standard (11-bit) data frame of at most 8 bytes: the real-time path's send."""
        if not 0 <= arbitration_id <= 0x7FF or len(data) > 8:
            raise can.CanOperationError(f"localbus: not a standard frame: id {arbitration_id:#x}, {len(data)} bytes")
        self.send_wire(WIRE_HEADER.pack(time.time(), arbitration_id, 0, len(data)) + data, arbitration_id, False,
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

    def _after_send(self, dead: list[str] | None, wires: list[bytes], now: float) -> None:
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

    def send_wire(self, wire: bytes, arb: int, ext: bool, timeout: float | None, error: bool = False) -> None:
        now = time.monotonic()
        self._membership_in_send(now)
        dead = None
        # an error frame's id is its error classes: no id filter applies to it
        for name, s in (list(self._peers.items()) if error else self._receivers(arb, ext)):
            if not self._put(s, wire, 1, timeout):
                dead = dead or []
                dead.append(name)
        # then the safety-net scan, after the frame is out
        self._after_send(dead, [wire], now)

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
        if not flags & _F_RTR and n == _HDR + dlc and dlc <= MAX_DATA:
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
            if dlc > MAX_DATA or end > n:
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
        lfd = self._lfd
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
                elif wire is not None or ev & _HANGUP:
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
            if not got and ev & _HANGUP:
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

    def fileno(self) -> int:
        """The epoll descriptor: readable when any link has frames."""
        return self._epoll.fileno()

    @property
    def peer_count(self) -> int:
        """Nodes this node currently sends to."""
        return len(self._peers)


    def close(self) -> None:
        """Close every link and remove our socket and filter files."""
        if self._closed:
            return
        self._closed = True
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
