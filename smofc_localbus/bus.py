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

import grp
import os
import re
import secrets
import time
from pathlib import Path
from typing import Any

import can
from can import BusABC, Message

from smofc_common.frameio import F_BRS as _F_BRS, F_ERR as _F_ERR, F_ESI as _F_ESI, F_EXT as _F_EXT
from smofc_common.frameio import F_FD as _F_FD, F_OWN as _F_OWN, F_RTR as _F_RTR, Frame, message_flags
from smofc_localbus.links import MAX_DATA, WIRE_HEADER, Links, compile_filters, matches

_CHANNEL_RE = re.compile(r"^[A-Za-z0-9_.-]{1,48}$")

__all__ = ["WIRE_HEADER", "LocalBus", "compile_filters", "default_bus_dir", "matches"]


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
    """A node on a host-local CAN channel (see the module docstring). Its links (sockets,
    peers, the frames read) are a :class:`~smofc_localbus.links.Links`, :attr:`raw`: the
    real-time path (:class:`~smofc_common.frameio.FrameIO`) calls that directly."""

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
        self._fd_allowed = bool(fd)
        self._name = f"{os.getpid()}-{secrets.token_hex(4)}"
        #: the links: send_frame / send_frames / recv_frame / maintain, the real-time path's
        self.raw = Links(self._dir, self._name, can_filters, bool(receive_own_messages), not ignore_rx_error_frames,
                         gid)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        # Connect to every node already there, so they learn of us on accept.
        self.raw._scan_peers()

    def _apply_filters(self, filters) -> None:
        # python-can's set_filters(), also from BusABC.__init__
        raw = getattr(self, "raw", None)
        if raw is not None:
            raw.apply_filters(filters)

    # --------------------------------------------------------- python-can API
    def send(self, msg: Message, timeout: float | None = None) -> None:
        data = bytes(msg.data or b"")
        if len(data) > (MAX_DATA if (msg.is_fd and self._fd_allowed) else 8):
            raise can.CanOperationError(f"localbus: {len(data)} data bytes do not fit a frame")
        if msg.is_fd and not self._fd_allowed:
            raise can.CanOperationError("localbus: CAN FD frame on a bus opened without fd=True")
        limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
        if not 0 <= msg.arbitration_id <= limit:
            raise can.CanOperationError(f"localbus: arbitration id {msg.arbitration_id:#x} out of range")
        flags = message_flags(msg)
        dlc = len(data) if not msg.is_remote_frame else (msg.dlc or 0)
        self.raw.send_wire(WIRE_HEADER.pack(time.time(), msg.arbitration_id, flags, dlc) + data, msg.arbitration_id,
                           bool(msg.is_extended_id), timeout, error=bool(msg.is_error_frame))

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        fr = self.raw.recv_frame(timeout)
        if fr is None:
            return None, True
        return self._to_message(fr), True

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

    # ------------------------------------------------------ the raw path's API
    def send_frame(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        """A standard (11-bit) data frame of at most 8 bytes (:meth:`Links.send_frame`)."""
        self.raw.send_frame(arbitration_id, data, timeout)

    def send_frames(self, frames: list[tuple[int, bytes]], timeout: float | None = None) -> None:
        """Standard data frames as one record per receiver (:meth:`Links.send_frames`)."""
        self.raw.send_frames(frames, timeout)

    def recv_frame(self, timeout: float | None = None) -> Frame | None:
        """The next frame that passes our filters, as (time, id, flags, data) (:meth:`Links.recv_frame`)."""
        return self.raw.recv_frame(timeout)

    def maintain(self) -> None:
        """Membership work now (:meth:`Links.maintain`)."""
        self.raw.maintain()

    def fileno(self) -> int:
        """The epoll descriptor: readable when any link has frames."""
        return self.raw.fileno()

    # ---------------------------------------------------------------- counters
    @property
    def peer_count(self) -> int:
        """Nodes this node currently sends to."""
        return self.raw.peer_count

    @property
    def tx_dropped(self) -> int:
        """Frames not delivered to some receiver because its queue was full."""
        return self.raw.tx_dropped

    @property
    def rx_malformed(self) -> int:
        """Wire records that were not a frame (should stay 0)."""
        return self.raw.rx_malformed

    @property
    def tx_filtered(self) -> int:
        """Frames not sent to a peer because its published filters reject them."""
        return self.raw.tx_filtered

    @property
    def _peers(self) -> dict:
        return self.raw._peers

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self.raw.close()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        base = default_bus_dir()
        try:
            names = sorted(p.name for p in base.iterdir() if p.is_dir())
        except OSError:
            return []
        return [{"interface": "localbus", "channel": n} for n in names]

