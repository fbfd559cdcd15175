"""The axes on one SYNC: one :class:`ControllerNode` per axis, with no I/O of its own (one
axis is the case N = 1).

The real-time shell (``loop.py``) drives it as it would drive one node::

    begin(k)                 -> the one SYNC frame of tick k (every axis starts its window)
    on_frame(...)            each frame to its axis by the node ID in its CAN ID; a
                             CTRL_COMMAND to all to every axis; True once every axis
                             has both samples
    end(k, now, lost)        -> every axis's VOLTAGE_CMD (loop.stop_together applied)
    after(k, delay)          -> every axis's status frames

Each axis has its own observer, detector, cascade and supervisor (the same core, N
instances). ``loop.stop_together`` (default on: a machine stops as one): when an axis
enters SAFE_STOP for a cause of its own, every running axis stops in the same tick with
reason ``axis_stopped``, and no axis starts or recovers while one is stopped for its own
cause. ESTOP goes to all (a broadcast CTRL_COMMAND); CLEAR to one node or all.
"""

from __future__ import annotations

from typing import Any

from smofc_protocol.addressing import node_of
from smofc_protocol.protocol import Codec
from smofc_daemon.daemon.node import ControllerNode, Frame
from smofc_daemon.daemon.supervision import R_AXIS_STOPPED, RUNNING, SAFE_STOP


class Axes:
    """The axes of one loop (module docstring); ``nodes`` in the config's order."""

    def __init__(self, nodes: list[ControllerNode], stop_together: bool):
        self.nodes = nodes
        self.stop_together = stop_together
        if len(nodes) > 1:
            for nd in nodes:
                nd.name_axis()  # several: each line a node logs says which axis
        #: frame id -> the axis it is for
        self.route = {aid: nd for nd in nodes for aid in nd.codec.accept_ids if node_of(aid) == nd.node_id}
        #: frame ids every axis consumes (CTRL_COMMAND to all)
        self.to_all = frozenset(aid for nd in nodes for aid in nd.codec.accept_ids if node_of(aid) == 0)
        #: counts what reaches the loop for no axis of ours (other nodes, extended frames)
        self.other = Codec(accept=set(), node=nodes[0].node_id, listen=tuple(nd.node_id for nd in nodes))
        self._waiting = len(nodes)

    def begin(self, k: int) -> Frame:
        sync = self.nodes[0].begin(k)
        for nd in self.nodes[1:]:
            nd.begin(k)
        self._waiting = len(self.nodes)
        return sync

    def on_frame(self, arbitration_id: int, data: bytes, flags: int, now_ns: int) -> bool:
        """One frame of tick k's window; True once every axis has both samples."""
        nd = self.route.get(arbitration_id)
        if nd is not None:
            before = nd.complete
            if nd.on_frame(arbitration_id, data, flags, now_ns) and not before:
                self._waiting -= 1
        elif arbitration_id in self.to_all and not flags:
            for nd in self.nodes:
                nd.on_frame(arbitration_id, data, flags, now_ns)
        else:
            self.other.decode_frame(arbitration_id, data, flags)
        return self._waiting <= 0

    def leaders(self) -> list[ControllerNode]:
        """The axes stopped by a cause of their own (with ``stop_together`` the others follow)."""
        if not self.stop_together:
            return []
        return [nd for nd in self.nodes if nd.state == SAFE_STOP and nd.reason != R_AXIS_STOPPED]

    def end(self, k: int, now_ns: int, bus_lost: bool = False) -> list[Frame]:
        """Every axis's command for tick k. An axis that stops for its own cause now stops
        the running others in this same tick (their 0 V replaces what their end() gave)."""
        if len(self.nodes) == 1:
            return [self.nodes[0].end(k, now_ns, bus_lost)]
        leaders = self.leaders()
        for nd in self.nodes:
            nd.peer_stopped = bool(leaders) and nd not in leaders
        cmds = [nd.end(k, now_ns, bus_lost) for nd in self.nodes]
        if self.stop_together and self.leaders():
            for i, nd in enumerate(self.nodes):
                if nd.state == RUNNING:
                    cmds[i] = nd.stop_for_peer(k, now_ns)
        return cmds

    def after(self, k: int, command_delay: float) -> list[Frame]:
        return [f for nd in self.nodes for f in nd.after(k, command_delay)]

    def periodic(self, now_ns: int, timing: Any) -> list[Frame]:
        return [f for nd in self.nodes for f in nd.periodic(now_ns, timing)]

    @property
    def complete(self) -> int:
        """Axes with both samples of this tick."""
        return sum(1 for nd in self.nodes if nd.complete)


__all__ = ["Axes"]
