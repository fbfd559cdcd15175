"""The asyncio client: :class:`AsyncClient`, the same methods as :class:`~smofc.client.Client`
as coroutines. The same session and operations (``smofc/client/ops.py``): the reader
thread wakes the event loop after each batch of frames, once however many came."""

from __future__ import annotations

import asyncio
import time
from types import TracebackType
from typing import Any, AsyncIterator, Callable, overload

from smofc.client import ops
from smofc.client.model import AxisStatus, NodeInfo, Sample
from smofc.client.session import Session, bus_kwargs
from smofc.client.sync import MAXLEN, StreamBase


class _Waker:
    """An asyncio.Event the reader thread sets, coalesced: one call into the loop per
    quiet-to-busy change, not one per frame."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.event = asyncio.Event()
        self._scheduled = False

    def __call__(self) -> None:  # the reader thread
        if not self._scheduled:
            self._scheduled = True
            try:
                self.loop.call_soon_threadsafe(self._set)
            except RuntimeError:  # the loop has closed
                pass

    def _set(self) -> None:
        self._scheduled = False
        self.event.set()


class AsyncSignalStream(StreamBase):
    """An async iterator of :class:`Sample` (see :class:`~smofc.client.sync.SignalStream`)."""

    def __init__(self, client: AsyncClient, node: int | None, timeout: float, maxlen: int):
        super().__init__(client._session, node, timeout, maxlen)
        self._c = client

    def __aiter__(self) -> AsyncIterator[Sample]:
        return self

    async def __anext__(self) -> Sample:
        q, s = self.queue, self._s
        with s.cond:
            if q.items:
                return q.items.popleft()
        if not await self._c._wait(lambda: bool(q.items) or q.closed, time.monotonic() + self.timeout):
            raise self._timed_out()
        with s.cond:
            if not q.items:
                raise StopAsyncIteration
            return q.items.popleft()

    def close(self) -> None:
        super().close()
        self._c._waker.event.set()


class AsyncClient:
    """``async with AsyncClient() as c: await c.status()``; the arguments of :class:`~smofc.client.Client`.
    Opening the bus and closing it run in a thread (they may take a moment)."""

    def __init__(self, can: dict[str, Any] | None = None, *, interface: str | None = None,
                 channel: str | None = None):
        self._kwargs = bus_kwargs(can, interface, channel)
        self._s: Session | None = None
        self._w: _Waker | None = None

    @property
    def _session(self) -> Session:
        if self._s is None:
            raise RuntimeError("AsyncClient: not open (use `async with AsyncClient() as c` or `await c.open()`)")
        return self._s

    @property
    def _waker(self) -> _Waker:
        assert self._w is not None
        return self._w

    async def open(self) -> AsyncClient:
        if self._s is None:
            self._s = await asyncio.to_thread(Session, self._kwargs)
            self._w = _Waker(asyncio.get_running_loop())
            self._s.wakers.append(self._w)
        return self

    async def close(self) -> None:
        if self._s is not None:
            s, self._s = self._s, None
            await asyncio.to_thread(s.close)

    async def __aenter__(self) -> AsyncClient:
        return await self.open()

    async def __aexit__(self, et: type[BaseException] | None, ev: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self.close()

    async def _wait(self, pred: Callable[[], bool], deadline: float) -> bool:
        s, ev = self._session, self._waker.event
        while True:
            ev.clear()
            with s.cond:
                s.check()
                if pred():
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                await asyncio.wait_for(ev.wait(), left)
            except asyncio.TimeoutError:
                pass

    async def _run(self, op: ops.Op[ops.T]) -> ops.T:
        try:
            w = next(op)
            while True:
                w = op.send(await self._wait(w.pred, w.deadline))
        except StopIteration as stop:
            return stop.value  # type: ignore[no-any-return]

    # ------------------------------------------------------------- reading
    async def discover(self, timeout: float = 0.5) -> list[NodeInfo]:
        return await self._run(ops.discover(self._session, timeout))

    @overload
    async def status(self, node: None = None, listen: float = ...,
                     max_age: float | None = ...) -> dict[int, AxisStatus]: ...

    @overload
    async def status(self, node: int, listen: float = ..., max_age: float | None = ...) -> AxisStatus: ...

    async def status(self, node: int | None = None, listen: float = 0.4,
                     max_age: float | None = None) -> dict[int, AxisStatus] | AxisStatus:
        out = await self._run(ops.status(self._session, node, listen, max_age))
        return out[node] if node is not None else out

    def signals(self, node: int | None = None, timeout: float = 1.0, maxlen: int = MAXLEN) -> AsyncSignalStream:
        return AsyncSignalStream(self, node, timeout, maxlen)

    async def wait_for(self, predicate: Callable[[dict[int, AxisStatus]], bool],
                       timeout: float) -> dict[int, AxisStatus]:
        return await self._run(ops.wait_for(self._session, predicate, timeout))

    # -------------------------------------------------------------- acting
    async def set_speed(self, rpm: float, profile: str = "step", node: int | None = None, confirm: bool = True,
                        **params: float) -> int:
        return await self._run(ops.set_speed(self._session, rpm, profile, node, confirm, params))

    async def inject(self, kind: str, node: int | None = None, at: float = 0.0, confirm: bool = True,
                     **params: float) -> int:
        return await self._run(ops.inject(self._session, kind, node, at, confirm, params))

    async def clear(self, target: str = "all", node: int | None = None) -> None:
        await self._run(ops.command(self._session, "clear", target, node))

    async def estop(self, target: str = "all") -> None:
        await self._run(ops.command(self._session, "estop", target, None))

    @property
    def frames(self) -> int:
        return self._session.view.frames
