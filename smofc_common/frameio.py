"""Raw CAN frames over any python-can bus: the real-time path's view of the transport.

A frame on the hot path is ``(timestamp, arbitration_id, flags, data)`` in, and
``(arbitration_id, data)`` out: no :class:`can.Message` is built, no python-can
software-filter loop runs, for the handful of frames each 2 ms tick moves. A bus that
offers that natively (``send_frame`` / ``recv_frame``, as ``smofc_localbus`` does) is used
as it is; any other python-can bus (SocketCAN on a rig) goes through python-can's own
``send`` / ``recv``. The code above this, the drive and the daemon, is the same either way.

``flags`` are the localbus wire flags: :data:`F_EXT` extended id, :data:`F_RTR` remote,
:data:`F_ERR` error frame, :data:`F_FD` CAN FD, :data:`F_BRS`, :data:`F_ESI`, and
:data:`F_OWN` for a frame of our own. A frame
with F_EXT, F_RTR or F_ERR is never one of our protocol's (all standard data frames).
For a remote frame ``flags >> 8`` is the length it asks for.
"""

from __future__ import annotations

from typing import Callable, Optional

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


class FrameIO:
    """``send(arbitration_id, data)``, ``send_many([(id, data), ...])`` and
    ``recv(timeout) -> Frame | None`` on ``bus``. ``send_many`` hands frames that belong
    together (a SYNC's answers) to the transport at once: the local bus wakes each
    receiver once for all of them; on other buses they go one by one.

    ``native=False`` forces python-can's generic path even on a bus that has a native
    one (the tests run both over the same local bus)."""

    send: Callable[[int, bytes], None]
    recv: Callable[[Optional[float]], Optional[Frame]]

    def __init__(self, bus: can.BusABC, native: bool = True):
        self.bus = bus
        self.native = native and hasattr(bus, "send_frame") and hasattr(bus, "recv_frame")
        if self.native:
            self.send = bus.send_frame  # type: ignore[attr-defined]
            self.recv = bus.recv_frame  # type: ignore[attr-defined]
            self.send_many = getattr(bus, "send_frames", self._send_each)
        else:
            self.send = self._send_message
            self.recv = self._recv_message
            self.send_many = self._send_each
        #: the transport's own upkeep at a moment the loop chooses (localbus: membership);
        #: nothing for a bus without it
        self.maintain = getattr(bus, "maintain", None) if self.native else None
        if self.maintain is None:
            self.maintain = _nothing

    def _send_each(self, frames: list[tuple[int, bytes]]) -> None:
        for a, d in frames:
            self.send(a, d)

    def _send_message(self, arbitration_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    def _recv_message(self, timeout: float | None) -> Frame | None:
        msg = self.bus.recv(timeout=timeout)
        if msg is None:
            return None
        flags = message_flags(msg) | ((msg.dlc << 8) if msg.is_remote_frame else 0) | (0 if msg.is_rx else F_OWN)
        return msg.timestamp, msg.arbitration_id, flags, b"" if msg.is_remote_frame else bytes(msg.data)

    def send_message(self, msg: can.Message) -> None:
        """A frame that is not on the hot path, as python-can builds it."""
        self.bus.send(msg)
