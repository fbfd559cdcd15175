"""One open bus and the thread that reads it into a :class:`BusView`.

The reader drains the bus continuously (the state is live whenever it is asked for, and
frames do not queue up in the socket while the caller is busy); callers wait on the
view's condition. Sends go out under a lock of their own, from the caller's thread.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

import can

from smofc_common.config import DEFAULT_CAN, ConfigError, check_can_section
from smofc_common.frameio import FrameIO

from smofc.client.errors import BadParameter, BusFailed
from smofc.client.view import BusView, can_filters, codec

#: frames fed to the view per wake-up of the waiters at most (a burst is handed on in
#: batches, so waiters see progress while it lasts)
BATCH = 64
#: the reader's longest wait for a frame, s: how long closing may wait for it to stop
READ_WAIT_S = 0.02
#: how long a send may wait for room in a slow receiver's queue, s (the local bus; a
#: request's few frames must reach every node)
SEND_TIMEOUT_S = 0.2


def bus_kwargs(can_section: dict[str, Any] | None, interface: str | None, channel: str | None) -> dict[str, Any]:
    """``can.Bus`` keyword arguments: the ``can:`` section (default: the local bus 'imdu'),
    ``interface`` and ``channel`` over it."""
    out = dict(DEFAULT_CAN if can_section is None else can_section)
    if interface is not None:
        out["interface"] = interface
    if channel is not None:
        out["channel"] = channel
    try:
        check_can_section(out)
    except ConfigError as exc:
        raise BadParameter(str(exc)) from None
    return out


class Session:
    """The bus, the view and the reader thread; ``close()`` stops the thread and shuts the bus."""

    def __init__(self, kwargs: dict[str, Any]):
        self.view = BusView(codec())
        self.codec = self.view.codec
        try:
            self.bus = can.Bus(**{**kwargs, "can_filters": can_filters(self.codec)})
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise BusFailed(f"can.Bus({', '.join(f'{k}={v!r}' for k, v in kwargs.items())}): {exc}") from exc
        self.io = FrameIO(self.bus)
        self.cond = threading.Condition()
        self.started = time.monotonic()
        self.error: BaseException | None = None
        #: frames sent that no node has yet shown it received (a request confirmed by its
        #: diagnostics clears it): closing waits for those to be delivered
        self.unconfirmed = False
        self._send_lock = threading.Lock()
        self._stop = False
        #: called (from the reader thread, outside the lock) after each batch: the asyncio
        #: client's wake-up
        self.wakers: list[Callable[[], None]] = []
        self._thread = threading.Thread(target=self._read, name="smofc-client-reader", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        recv, view, mono = self.io.recv, self.view, time.monotonic
        try:
            while not self._stop:
                fr = recv(READ_WAIT_S)
                if fr is None:
                    continue
                with self.cond:
                    n = 0
                    while fr is not None:
                        view.feed(fr[0], fr[1], fr[2], fr[3], mono())
                        n += 1
                        fr = recv(0.0) if n < BATCH else None
                    self.cond.notify_all()
                for w in self.wakers:
                    w()
        except BaseException as exc:  # noqa: BLE001 - handed to every waiter as BusFailed
            with self.cond:
                self.error = exc
                self.cond.notify_all()
            for w in self.wakers:
                w()

    def check(self) -> None:
        """Raise :class:`BusFailed` if the reader has died."""
        if self.error is not None:
            raise BusFailed(f"the bus failed: {self.error!r}") from self.error

    def send(self, msgs: list[can.Message]) -> None:
        self.check()
        with self._send_lock:
            for m in msgs:
                try:
                    self.bus.send(m, timeout=SEND_TIMEOUT_S)
                except (can.CanError, OSError) as exc:
                    raise BusFailed(f"send 0x{m.arbitration_id:03X}: {exc}") from exc
                self.unconfirmed = True

    def wait(self, pred: Callable[[], bool], deadline: float) -> bool:
        """Block until ``pred()`` (evaluated under the lock) or the monotonic ``deadline``."""
        with self.cond:
            while True:
                self.check()
                if pred():
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(left)

    def close(self) -> None:
        if self._stop:
            return
        if self.unconfirmed:
            # every node's link takes what we sent before we leave the bus
            time.sleep(0.05)
        self._stop = True
        self._thread.join(2.0)
        self.bus.shutdown()
