"""The running system from Python: :class:`Client` (blocking) and :class:`AsyncClient`
(asyncio), the same methods, over any python-can bus (the local bus, SocketCAN).

    from smofc.client import Client
    with Client(channel="imdu") as c:
        c.set_speed(200, profile="ramp_hold", ramp_s=1.0)
        c.wait_for(lambda axes: axes[1].state == "RUNNING", timeout=5)
        c.inject("abrupt", magnitude_rpm=50)

``smofc status``, ``inject``, ``ref``, ``clear`` and ``estop`` are shells over it.
Layout: ``view.py`` decodes (no I/O), ``requests.py`` builds and checks the frames,
``ops.py`` holds each request once, ``session.py`` the bus and its reader thread,
``sync.py`` and ``aio.py`` the two clients.
"""

from typing import TYPE_CHECKING, Any

from smofc.client.errors import BadParameter, BusFailed, ClientError, ClientTimeout, NoAnswer, Refused
from smofc.client.model import AxisStatus, Counters, Losses, NodeInfo, Sample
from smofc.client.sync import Client, SignalStream

if TYPE_CHECKING:
    from smofc.client.aio import AsyncClient, AsyncSignalStream


def __getattr__(name: str) -> Any:
    # the asyncio client on first use: asyncio costs a tool's start (`smofc status`) 70 ms
    # here, seconds in the SocketCAN guest, and the tools are blocking
    if name in ("AsyncClient", "AsyncSignalStream"):
        from smofc.client import aio

        return getattr(aio, name)
    raise AttributeError(f"module 'smofc.client' has no attribute {name!r}")


__all__ = ["AsyncClient", "AsyncSignalStream", "AxisStatus", "BadParameter", "BusFailed", "Client", "ClientError",
           "ClientTimeout", "Counters", "Losses", "NoAnswer", "NodeInfo", "Refused", "Sample", "SignalStream"]
