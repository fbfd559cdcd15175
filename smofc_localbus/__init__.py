"""A host-local, brokerless, multi-process CAN bus for python-can.

Each node of a channel listens on a Unix SOCK_SEQPACKET socket in the channel's
directory and keeps one connection to every other node, so a frame costs one kernel
hop from sender to receiver. See :mod:`smofc_localbus.bus` for the semantics.
"""

from smofc_common.compiled import attach

attach(__name__, __path__)  # the links (smofc_localbus.links) run compiled with the core

from smofc_localbus.bus import LocalBus, default_bus_dir  # noqa: E402

__all__ = ["LocalBus", "default_bus_dir"]
