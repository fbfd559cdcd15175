"""Raw frames on a python-can SocketCAN bus's own socket: the real-time path on a rig.

python-can's ``SocketcanBus`` opens the ``CAN_RAW`` socket (kernel filters, error-frame
mask, ``SO_TIMESTAMPNS``, ``CAN_RAW_RECV_OWN_MSGS``); this reads and writes that same
socket as :mod:`smofc_common.frameio` frames, for two reasons:

* **Own frames.** python-can sets ``is_rx = not MSG_DONTROUTE``, and the kernel sets
  MSG_DONTROUTE on every frame *created on this host* (Documentation/networking/can.rst,
  "RAW socket option CAN_RAW_RECV_OWN_MSGS"): on vcan0 that is every frame, and on can0
  every frame another local process sent. Taken as "own" it made the drive drop every
  SYNC. A frame this very socket sent carries MSG_CONFIRM; that, and only that, is
  :data:`~smofc_common.frameio.F_OWN` here, as on the local bus.
* **Cost.** No :class:`can.Message` per frame and no python-can filter loop (the kernel
  filters exactly), as on the local bus's native path.

Errors the socket reports are not exceptions on the hot path: a full transmit queue
(ENOBUFS, what a CAN driver answers when the bus cannot take frames) drops the frame
and counts it; a link that is down or gone (ENETDOWN, ENODEV, ENXIO) is reported in
:attr:`SocketcanFrames.link_down` (the loop turns it into a SAFE_STOP cause) until a
send succeeds again.

Frames the kernel drops because this socket's receive queue was full (its reader was too
slow or stopped) are counted from the socket itself (``SO_RXQ_OVFL``: the drop count rides
on the next frame read) in :attr:`SocketcanFrames.rx_dropped`: a loop or a tap knows what
it missed, not only what it heard.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
from typing import Any

from smofc_common.frameio import F_BRS, F_ERR, F_ESI, F_EXT, F_FD, F_OWN, F_RTR, Frame

CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
CAN_EFF_MASK, CAN_SFF_MASK = 0x1FFFFFFF, 0x7FF
CAN_MTU, CANFD_MTU = 16, 72
CANFD_BRS, CANFD_ESI = 0x01, 0x02
#: <asm-generic/socket.h>; the socket module does not export it
SO_TIMESTAMPNS = 35
#: <asm-generic/socket.h>: the socket's drop count as ancillary data (u32, cumulative)
SO_RXQ_OVFL = 40
#: root may set a receive buffer above net.core.rmem_max
SO_RCVBUFFORCE = 33
#: struct can_frame's header: can_id, len, flags (FD), two reserved bytes
_HEAD = struct.Struct("=IBB2x")
_TIMESPEC = struct.Struct("@qq")
_DROPS = struct.Struct("@I")
_ANC = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_DROPS.size)
_PAD = bytes(8)
#: errors meaning "no link": the interface is down, gone or not there
LINK_ERRNOS = frozenset((errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.ENETUNREACH))
MSG_CONFIRM = getattr(socket, "MSG_CONFIRM", 0x800)


def is_socketcan(bus: object) -> bool:
    """A python-can SocketCAN bus (its raw socket is ``bus.socket``)."""
    return type(bus).__name__ == "SocketcanBus" and isinstance(getattr(bus, "socket", None), socket.socket)


class SocketcanFrames:
    """``send_frame``, ``send_frames`` and ``recv_frame`` of the local bus's native API,
    on the raw socket of a python-can ``SocketcanBus``."""

    def __init__(self, bus: Any, rcvbuf: int | None = None) -> None:
        """``rcvbuf``: the receive buffer, bytes (the kernel's default, ~200 KiB, holds a
        few hundred frames: a reader stopped that long loses the rest); above
        ``net.core.rmem_max`` it needs CAP_NET_ADMIN."""
        self.sock: socket.socket = bus.socket
        self._fileno = self.sock.fileno()
        #: frames the kernel dropped for this socket's full receive queue (SO_RXQ_OVFL)
        self.rx_dropped = 0
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        except OSError:  # a kernel without it: the count stays 0, and says so in rx_drops_known
            self.rx_drops_known = False
        else:
            self.rx_drops_known = True
        if rcvbuf is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, rcvbuf)
            except PermissionError:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.tx_dropped = 0  #: frames the transmit queue refused (ENOBUFS/EAGAIN)
        self.link_errors = 0  #: send or receive errors meaning the link is down or gone
        self.link_down = False  #: the last link error has not been followed by a good send
        self.last_errno = 0

    # ------------------------------------------------------------------- send
    def send_frame(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """A standard data frame of at most 8 bytes; never blocks (``timeout`` unused)."""
        try:
            self.sock.send(_HEAD.pack(arbitration_id & CAN_SFF_MASK, len(data), 0) + data + _PAD[len(data):],
                           socket.MSG_DONTWAIT)
        except OSError as exc:
            self._send_error(exc)
            return
        if self.link_down:
            self.link_down = False

    def send_frames(self, frames: list[tuple[int, bytes]], timeout: float | None = None) -> None:
        for a, d in frames:
            self.send_frame(a, d)

    def _send_error(self, exc: OSError) -> None:
        self.last_errno = exc.errno or 0
        if exc.errno in (errno.ENOBUFS, errno.EAGAIN):
            self.tx_dropped += 1
        elif exc.errno in LINK_ERRNOS:
            self.link_errors += 1
            self.link_down = True
        else:
            raise exc

    # ---------------------------------------------------------------- receive
    def recv_frame(self, timeout: float | None = None) -> Frame | None:
        """The next frame as ``(time, id, flags, data)``, waiting at most ``timeout`` s
        (None: forever). ``time`` is the kernel's receive stamp (CLOCK_REALTIME, s), as
        the local bus's; a link error returns None at once (and is recorded)."""
        if timeout is None or timeout > 0:
            try:
                ready = select.select((self._fileno,), (), (), timeout)[0]
            except InterruptedError:
                return None
            if not ready:
                return None
        try:
            cf, anc, mflags, _addr = self.sock.recvmsg(CANFD_MTU, _ANC, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            if exc.errno in LINK_ERRNOS:
                self.link_errors += 1
                self.link_down = True
                self.last_errno = exc.errno
                return None
            raise
        if len(anc) > 1:  # the kernel adds the drop count only once there is one
            self.rx_dropped = drops(anc, self.rx_dropped)
        return parse(cf, anc, mflags)

    def counters(self) -> dict[str, int]:
        return {"tx_dropped": self.tx_dropped, "rx_dropped": self.rx_dropped, "link_errors": self.link_errors}


def drops(anc: list[tuple[int, int, bytes]], last: int) -> int:
    """The socket's cumulative drop count from a ``recvmsg``'s ancillary data (``last`` if
    it carries none)."""
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(payload) >= _DROPS.size:
            return int(_DROPS.unpack_from(payload)[0])
    return last


def parse(cf: bytes, anc: list[tuple[int, int, bytes]], mflags: int) -> Frame:
    """One ``recvmsg`` result as a frame (module docstring for what ``F_OWN`` means)."""
    can_id, n, fdflags = _HEAD.unpack_from(cf)
    ts = 0.0
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            ts = sec + nsec * 1e-9
    flags = F_OWN if mflags & MSG_CONFIRM else 0
    if len(cf) == CANFD_MTU:
        flags |= F_FD | (F_BRS if fdflags & CANFD_BRS else 0) | (F_ESI if fdflags & CANFD_ESI else 0)
    if can_id & CAN_ERR_FLAG:
        # the error class bits stand in the id (<linux/can/error.h>); details in data
        return ts, can_id & CAN_EFF_MASK, flags | F_ERR, cf[8:8 + n]
    if can_id & CAN_EFF_FLAG:
        flags |= F_EXT
        arb = can_id & CAN_EFF_MASK
    else:
        arb = can_id & CAN_SFF_MASK
    if can_id & CAN_RTR_FLAG:
        return ts, arb, flags | F_RTR | (n << 8), b""
    return ts, arb, flags, cf[8:8 + n]
