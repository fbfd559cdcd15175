"""The blocking client: :class:`Client`."""

from __future__ import annotations

import time
from types import TracebackType
from typing import Any, Callable, Iterator, overload

from smofc.client import ops
from smofc.client.errors import ClientTimeout
from smofc.client.model import AxisStatus, Losses, NodeInfo, Sample
from smofc.client.session import Session, bus_kwargs
from smofc.client.view import SampleQueue

#: samples a stream holds for a consumer that falls behind: 2 s of a 500 Hz loop's 4 axes
MAXLEN = 4000


class StreamBase:
    """What both clients' streams share: the queue the view fills, its losses, closing."""

    def __init__(self, session: Session, node: int | None, timeout: float, maxlen: int):
        self._s = session
        self.queue = SampleQueue(node, maxlen)
        self.timeout = timeout
        with session.cond:
            session.view.queues.append(self.queue)

    def _timed_out(self) -> ClientTimeout:
        return ClientTimeout(f"signals(node={self.queue.node!r}): no sample within {self.timeout:g} s")

    def losses(self) -> Losses:
        with self._s.cond:
            return self.queue.losses()

    def close(self) -> None:
        """No more samples: iteration ends once those queued are taken."""
        with self._s.cond:
            self.queue.closed = True
            if self.queue in self._s.view.queues:
                self._s.view.queues.remove(self.queue)
            self._s.cond.notify_all()


class SignalStream(StreamBase):
    """An iterator of :class:`Sample`; :meth:`losses` says what it missed so far.
    Iteration ends with :class:`ClientTimeout` when no sample comes within ``timeout``
    (a controller that stopped sending is an error, not the end of the data)."""

    def __iter__(self) -> Iterator[Sample]:
        return self

    def __next__(self) -> Sample:
        s, q = self._s, self.queue
        with s.cond:
            if not q.items:
                items = q.items
                if not s.wait(lambda: bool(items) or q.closed, time.monotonic() + self.timeout):
                    raise self._timed_out()
                if not q.items:
                    raise StopIteration
            return q.items.popleft()


class Client:
    """The running system, from Python: ``with Client() as c: c.status()``.

    ``can`` is a ``can:`` section (the ``can.Bus`` keyword arguments of the daemon's and
    the drive's configs; default: the local bus 'imdu'); ``interface`` and ``channel``
    go over it. The bus is read from the moment the client opens, and closed on exit.
    ``node=None`` means every axis for what reads (status, signals) and every node for
    clear; for what acts on one axis (set_speed, inject) the one axis on the bus, and
    :class:`~smofc.client.errors.BadParameter` if there are several."""

    def __init__(self, can: dict[str, Any] | None = None, *, interface: str | None = None,
                 channel: str | None = None):
        self._s = Session(bus_kwargs(can, interface, channel))

    # ---------------------------------------------------------- lifetime
    def close(self) -> None:
        """Stop reading and shut the bus (what was sent is delivered first)."""
        self._s.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------- reading
    def discover(self, timeout: float = 0.5) -> list[NodeInfo]:
        """The drives and controllers whose heartbeats are heard, listening ``timeout`` s
        after the client opened (at once if it has listened that long already)."""
        return ops.run(self._s, ops.discover(self._s, timeout))

    @overload
    def status(self, node: None = None, listen: float = ...,
                     max_age: float | None = ...) -> dict[int, AxisStatus]: ...

    @overload
    def status(self, node: int, listen: float = ..., max_age: float | None = ...) -> AxisStatus: ...

    def status(self, node: int | None = None, listen: float = 0.4,
                     max_age: float | None = None) -> dict[int, AxisStatus] | AxisStatus:
        """Every axis heard, by node (or ``node``'s alone), as the bus shows it now;
        ``listen``: how long after opening the client first listens, s; ``max_age``: leave
        out frames heard longer ago than this, s (None: keep the last of each)."""
        out = ops.run(self._s, ops.status(self._s, node, listen, max_age))
        return out[node] if node is not None else out

    def signals(self, node: int | None = None, timeout: float = 1.0, maxlen: int = MAXLEN) -> SignalStream:
        """Every tick's :class:`Sample` of ``node`` (None: every axis), from now on."""
        return SignalStream(self._s, node, timeout, maxlen)

    def wait_for(self, predicate: Callable[[dict[int, AxisStatus]], bool], timeout: float) -> dict[int, AxisStatus]:
        """Until ``predicate(status by node)`` is true (checked as frames come); returns that
        status. :class:`~smofc.client.errors.ClientTimeout` after ``timeout`` s."""
        return ops.run(self._s, ops.wait_for(self._s, predicate, timeout))

    # -------------------------------------------------------------- acting
    def set_speed(self, rpm: float, profile: str = "step", node: int | None = None, confirm: bool = True,
                  **params: float) -> int:
        """A new speed reference: ``profile`` (step, ramp_hold, trapezoid, reversal, sine,
        staircase, stop) to ``rpm`` with its other parameters (``ramp_s=...``). With
        ``confirm`` the controller's CTRL_DIAG must show it was not refused. Returns the node."""
        return ops.run(self._s, ops.set_speed(self._s, rpm, profile, node, confirm, params))

    def inject(self, kind: str, node: int | None = None, at: float = 0.0, confirm: bool = True,
               **params: float) -> int:
        """A speed-sensor fault into the drive (``smofc inject`` kinds and parameters,
        e.g. ``inject("abrupt", magnitude_rpm=50)``), ``at`` s after it arrives. Checked
        against the fault table before anything is sent; with ``confirm`` the drive's
        DRIVE_DIAG must show it was not refused. Returns the node."""
        return ops.run(self._s, ops.inject(self._s, kind, node, at, confirm, params))

    def clear(self, target: str = "all", node: int | None = None) -> None:
        """CLEAR to ``target`` (all, ctrl, drive) of ``node`` or of every node."""
        ops.run(self._s, ops.command(self._s, "clear", target, node))

    def estop(self, target: str = "all") -> None:
        """ESTOP to every node: the machine stops as one."""
        ops.run(self._s, ops.command(self._s, "estop", target, None))

    @property
    def frames(self) -> int:
        """Frames decoded since the client opened."""
        return self._s.view.frames
