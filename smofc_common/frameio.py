"""Raw CAN frames over any python-can bus: the real-time path's view of the transport.

A frame on the hot path is ``(timestamp, arbitration_id, flags, data)`` in, and
``(arbitration_id, data)`` out: no :class:`can.Message` is built, no python-can
software-filter loop runs, for the handful of frames each 2 ms tick moves. A bus that
offers that natively (``send_frame`` / ``recv_frame``, as ``smofc_localbus`` does) is used
as it is; a SocketCAN bus (vcan0, can0 on a rig) through its raw socket
(:mod:`smofc_common.socketcan`); any other python-can bus through python-can's own
``send`` / ``recv``. The code above this, the drive and the daemon, is the same either way.

Error frames never reach the code above: :class:`FrameIO` reads them into
:class:`BusHealth` (bus-off, error-passive, counts) and goes on to the next frame, on
every transport alike. ``FrameIO.lost`` says the bus cannot carry our frames now: the
controller reported bus-off and has not restarted, or the link is down or gone.

``flags`` are the localbus wire flags: :data:`F_EXT` extended id, :data:`F_RTR` remote,
:data:`F_ERR` error frame, :data:`F_FD` CAN FD, :data:`F_BRS`, :data:`F_ESI`, and
:data:`F_OWN` for a frame of our own. A frame
with F_EXT, F_RTR or F_ERR is never one of our protocol's (all standard data frames).
For a remote frame ``flags >> 8`` is the length it asks for.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import errno
import time

import can

F_EXT, F_RTR, F_ERR, F_FD, F_BRS, F_ESI = 1, 2, 4, 8, 16, 32
#: not on the wire: a frame of our own, received because of ``receive_own_messages``
F_OWN = 64
#: flags that make a frame something other than a standard data frame of our protocol
NOT_DATA = F_EXT | F_RTR | F_ERR

Frame = tuple[float, int, int, bytes]


def message_flags(msg: can.Message) -> int:
    return ((F_EXT if msg.is_extended_id else 0) | (F_RTR if msg.is_remote_frame else 0)
            | (F_ERR if msg.is_error_frame else 0) | (F_FD if msg.is_fd else 0)
            | (F_BRS if msg.bitrate_switch else 0) | (F_ESI if msg.error_state_indicator else 0))


def _nothing() -> None:
    pass


# <linux/can/error.h>: error classes in the id, controller details in data[1]
CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, CAN_ERR_CRTL = 0x040, 0x100, 0x004
CAN_ERR_CRTL_WARNING = 0x04 | 0x08  #: RX_WARNING | TX_WARNING
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  #: RX_PASSIVE | TX_PASSIVE
CAN_ERR_CRTL_ACTIVE = 0x40


class BusHealth:
    """What the CAN controller reported in its error frames (SocketCAN's error-frame
    classes; the local bus carries the same frames). Bus-off lasts until the controller
    says it restarted (``restart-ms``, or ``ip link set canX type can restart``);
    error-passive until it says it is active again. Error-passive still carries frames:
    reported and counted, it stops nothing."""

    def __init__(self) -> None:
        self.error_frames = 0
        self.bus_off = False
        self.bus_off_events = 0
        self.error_passive = False
        self.error_passive_events = 0
        self.error_warning = False

    def on_error_frame(self, classes: int, data: bytes) -> None:
        self.error_frames += 1
        ctrl = data[1] if len(data) > 1 and classes & CAN_ERR_CRTL else 0
        if classes & CAN_ERR_RESTARTED or ctrl & CAN_ERR_CRTL_ACTIVE:
            self.bus_off = self.error_passive = self.error_warning = False
        if classes & CAN_ERR_BUSOFF:
            if not self.bus_off:
                self.bus_off_events += 1
            self.bus_off = True
        if ctrl & CAN_ERR_CRTL_PASSIVE:
            if not self.error_passive:
                self.error_passive_events += 1
            self.error_passive = True
        if ctrl & CAN_ERR_CRTL_WARNING:
            self.error_warning = True

    def counters(self) -> dict[str, int]:
        return {"error_frames": self.error_frames, "bus_off_events": self.bus_off_events,
                "error_passive_events": self.error_passive_events}


class FrameIO:
    """``send(arbitration_id, data)``, ``send_many([(id, data), ...])`` and
    ``recv(timeout) -> Frame | None`` on ``bus``. ``send_many`` hands frames that belong
    together (a SYNC's answers) to the transport at once: the local bus wakes each
    receiver once for all of them; on other buses they go one by one.

    ``native=False`` forces python-can's generic path even on a bus that has a native
    one (the tests run both over the same local bus). ``rcvbuf``: a SocketCAN socket's
    receive buffer, bytes (:class:`~smofc_common.socketcan.SocketcanFrames`)."""

    send: Callable[[int, bytes], None]
    _recv: Callable[[Optional[float]], Optional[Frame]]

    def __init__(self, bus: can.BusABC, native: bool = True, rcvbuf: int | None = None):
        from smofc_common.socketcan import SocketcanFrames, is_socketcan

        self.bus = bus
        self.health = BusHealth()
        #: the SocketCAN raw path, when the bus is one (its link state and drops)
        self.socketcan: SocketcanFrames | None = None
        # the local bus hands out its links (`raw`, compiled with the core) for the hot path:
        # their methods are called directly, not through the bus's forwarding ones
        raw = getattr(bus, "raw", None)
        path: Any = raw if raw is not None and hasattr(raw, "recv_frame") else bus
        self.native = native and hasattr(path, "send_frame") and hasattr(path, "recv_frame")
        if self.native:
            self.send = path.send_frame
            self._recv = path.recv_frame
            self.send_many = getattr(path, "send_frames", self._send_each)
        elif native and is_socketcan(bus):
            self.native = True
            self.socketcan = sc = SocketcanFrames(bus, rcvbuf)
            self.send, self._recv, self.send_many = sc.send_frame, sc.recv_frame, sc.send_frames
        else:
            self.send = self._send_message
            self._recv = self._recv_message
            self.send_many = self._send_each
        #: is_rx False is "own" on the local bus and python-can's virtual bus; on SocketCAN
        #: it means "created on this host" (every frame on vcan0): never taken as own there
        self._own_from_is_rx = not is_socketcan(bus)
        self._last_key = (False, False, False, False)
        #: the transport's own upkeep at a moment the loop chooses (localbus: membership);
        #: nothing for a bus without it
        upkeep = getattr(path, "maintain", None) if self.native else None
        self.maintain: Callable[[], None] = upkeep if upkeep is not None else _nothing

    def recv(self, timeout: float | None) -> Frame | None:
        """The next frame that is not an error frame (those go to :attr:`health`), within
        ``timeout`` s (None: forever)."""
        fr = self._recv(timeout)
        if fr is None or not fr[2] & F_ERR:
            return fr
        deadline = None if timeout is None else time.monotonic() + timeout
        while fr is not None and fr[2] & F_ERR:
            self.health.on_error_frame(fr[1], fr[3])
            fr = self._recv(None if deadline is None else max(0.0, deadline - time.monotonic()))
        return fr

    @property
    def lost(self) -> bool:
        """The bus cannot carry our frames: bus-off not yet restarted, or no link."""
        return self.health.bus_off or (self.socketcan is not None and self.socketcan.link_down)

    def state_text(self) -> str:
        """The bus as the shells report it: ``ok``, or what is wrong."""
        h, sc = self.health, self.socketcan
        parts = []
        if sc is not None and sc.link_down:
            parts.append(f"link down ({errno.errorcode.get(sc.last_errno, sc.last_errno)})")
        if h.bus_off:
            parts.append("bus-off")
        elif h.error_passive:
            parts.append("error-passive")
        elif h.error_warning:
            parts.append("error-warning")
        return ", ".join(parts) or "ok"

    def state_change(self) -> str | None:
        """:meth:`state_text` when it differs from the last call's (first call: None if ok)."""
        h, sc = self.health, self.socketcan
        key = (sc is not None and sc.link_down, h.bus_off, h.error_passive, h.error_warning)
        if key == self._last_key:  # the shells ask every loop: no string unless it changed
            return None
        self._last_key = key
        return self.state_text()

    def counters(self) -> dict[str, int]:
        """The error frames seen and, on SocketCAN, the socket's drops and link errors."""
        out = self.health.counters()
        if self.socketcan is not None:
            out.update(self.socketcan.counters())
        return out

    def _send_each(self, frames: list[tuple[int, bytes]]) -> None:
        for a, d in frames:
            self.send(a, d)

    def _send_message(self, arbitration_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    def _recv_message(self, timeout: float | None) -> Frame | None:
        msg = self.bus.recv(timeout=timeout)
        if msg is None:
            return None
        own = F_OWN if self._own_from_is_rx and not msg.is_rx else 0
        flags = message_flags(msg) | ((msg.dlc << 8) if msg.is_remote_frame else 0) | own
        return msg.timestamp, msg.arbitration_id, flags, b"" if msg.is_remote_frame else bytes(msg.data)

    def send_message(self, msg: can.Message) -> None:
        """A frame that is not on the hot path, as python-can builds it."""
        self.bus.send(msg)
