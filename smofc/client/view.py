"""The bus as the client sees it, decoded once: no I/O, no threads.

Frames go in (:meth:`BusView.feed`), and the state comes out: the last frame of each
kind per node, the nodes heard and when, and each controller's samples handed to the
streams that subscribed (:class:`SampleQueue`). The client's threads and event loops
around it only wait; every decoding lives here, so the blocking and the asyncio client
(and the CLI tools on them) read the bus one way.
"""

from __future__ import annotations

import collections
from typing import Any

from smofc_protocol.addressing import node_of
from smofc_protocol.protocol import EVERY_NODE, Codec

from smofc.client.model import AxisStatus, Counters, Losses, NodeInfo, Sample

#: what the client decodes: heartbeats, the controllers' status and signals, the drives'
#: samples (for the measured speed and current), diagnostics. Not SYNC, the voltage
#: commands or the drive's truth: the client is not woken for those.
CONSUMED = ("DRIVE_HEARTBEAT", "CTRL_HEARTBEAT", "CTRL_STATUS", "CTRL_SIGNALS", "DRIVE_ENCODER", "DRIVE_CURRENT",
            "CTRL_TIMING", "CTRL_DIAG", "DRIVE_DIAG", "DRIVE_DIAG2")
ROLES = {"DRIVE_HEARTBEAT": "drive", "CTRL_HEARTBEAT": "controller"}
#: a node whose heartbeat (10 Hz) has not been heard for this long is gone, s
GONE_S = 0.5
#: a counter step larger than this is a new sequence (a restarted controller), not a gap
RESTART_STEP = 1000


def codec() -> Codec:
    """The client's codec: every node's frames of the kinds in :data:`CONSUMED`."""
    return Codec(accept=set(CONSUMED), listen=EVERY_NODE)


def can_filters(c: Codec) -> list[dict[str, Any]]:
    """One filter per consumed message, every node (the node ID is the low 5 bits)."""
    return [{"can_id": c.bases[name], "can_mask": 0x7E0, "extended": False} for name in CONSUMED]


class SampleQueue:
    """The samples of one :meth:`signals` stream, bounded: a consumer ``maxlen`` samples
    behind loses the oldest, counted in ``overflow``. ``node`` None: every axis."""

    def __init__(self, node: int | None, maxlen: int):
        self.node = node
        self.items: collections.deque[Sample] = collections.deque()
        self.maxlen = maxlen
        self.received = self.gaps = self.overflow = self.restarts = 0
        self._last: dict[int, int] = {}
        self._step: dict[int, int] = {}
        self.closed = False

    def push(self, s: Sample) -> None:
        if self.node is not None and s.node != self.node:
            return
        last = self._last.get(s.node)
        self._last[s.node] = s.counter
        if last is not None:
            d = (s.counter - last) & 0xFFFF
            if d == 0 or d > RESTART_STEP:
                self.restarts += 1
            else:
                # the controller's status_decimation is the smallest step seen
                step = self._step[s.node] = min(self._step.get(s.node, d), d)
                self.gaps += d // step - 1
        self.received += 1
        if len(self.items) >= self.maxlen:
            self.items.popleft()
            self.overflow += 1
        self.items.append(s)

    def losses(self) -> Losses:
        return Losses(received=self.received, gaps=self.gaps, overflow=self.overflow, restarts=self.restarts)


class BusView:
    """The last frame of each kind per node, the nodes heard, the samples."""

    def __init__(self, c: Codec | None = None):
        self.codec = c or codec()
        ch = self.codec.choices
        self._names = {(m, s): ch(m, s) for m, s in (
            ("CTRL_STATUS", "mode"), ("CTRL_HEARTBEAT", "state"), ("CTRL_HEARTBEAT", "mode"),
            ("CTRL_HEARTBEAT", "reason"), ("DRIVE_HEARTBEAT", "state"), ("DRIVE_HEARTBEAT", "fault_kind"))}
        self._mode = self._names[("CTRL_STATUS", "mode")]
        self.last: dict[int, dict[str, dict[str, Any]]] = {}
        #: frames of each kind heard per node, counting (requests wait for the next ones)
        self.count: dict[int, collections.Counter[str]] = {}
        #: node -> message -> monotonic time it was last heard, s
        self.at: dict[int, dict[str, float]] = {}
        #: (node, role) -> monotonic time of its last heartbeat, s
        self.heard: dict[tuple[int, str], float] = {}
        self.frames = 0  #: frames decoded
        self.orphan_signals = 0  #: CTRL_SIGNALS without the CTRL_STATUS of its tick
        self._pending: dict[int, tuple[float, dict[str, Any]]] = {}
        self.queues: list[SampleQueue] = []

    def name(self, message: str, signal: str, value: Any) -> str:
        return self._names[(message, signal)].get(int(value), str(value))

    def feed(self, ts: float, arbitration_id: int, flags: int, data: bytes, now: float) -> None:
        """One frame read at monotonic time ``now`` (``ts``: its bus time)."""
        d = self.codec.decode_frame(arbitration_id, data, flags)
        if d is None:
            return
        name, v = d
        node = node_of(arbitration_id)
        self.frames += 1
        per = self.last.get(node)
        if per is None:
            per = self.last[node] = {}
            self.count[node] = collections.Counter()
            self.at[node] = {}
        per[name] = v
        self.at[node][name] = now
        self.count[node][name] += 1
        if name == "CTRL_STATUS":
            pending = self._pending.get(node)
            if pending is not None:  # a tick without samples: no CTRL_SIGNALS came
                self._emit(node, pending, None)
            self._pending[node] = (ts, v)
        elif name == "CTRL_SIGNALS":
            pending = self._pending.pop(node, None)
            if pending is None:
                self.orphan_signals += 1
            else:
                self._emit(node, pending, v)
        else:
            role = ROLES.get(name)
            if role is not None:
                self.heard[(node, role)] = now

    def _emit(self, node: int, status: tuple[float, dict[str, Any]], sg: dict[str, Any] | None) -> None:
        if not self.queues:
            return
        ts, st = status
        r = sg["rls_r"] if sg is not None else 0.0
        s = Sample(node=node, counter=int(st["counter"]), t=ts, mode=self._mode.get(int(st["mode"]), str(st["mode"])),
                   w_hat_rpm=st["omega_hat"], residual_rpm=st["residual"], threshold_rpm=st["threshold"],
                   w_ref_rpm=sg["w_ref"] if sg is not None else None, i_ref_a=sg["i_ref"] if sg is not None else None,
                   voltage_v=sg["voltage"] if sg is not None else None, rls_r_ohm=r if r else None)
        for q in self.queues:
            q.push(s)

    # ------------------------------------------------------------ reading
    def nodes(self, now: float, role: str | None = None) -> list[NodeInfo]:
        """The nodes whose heartbeat was heard within :data:`GONE_S`, by node and role."""
        out = []
        for (node, r), t in sorted(self.heard.items()):
            if (role is not None and r != role) or now - t > GONE_S:
                continue
            msg = "DRIVE_HEARTBEAT" if r == "drive" else "CTRL_HEARTBEAT"
            hb = self.last[node][msg]
            out.append(NodeInfo(node=node, role=r, state=self.name(msg, "state", hb["state"]),
                                protocol=int(hb["protocol"]), uptime_s=hb["uptime"] if r == "drive" else None,
                                age_s=now - t))
        return out

    def _fresh(self, node: int, now: float, max_age: float | None) -> dict[str, dict[str, Any]]:
        f = self.last.get(node, {})
        if max_age is None:
            return f
        at = self.at[node]
        return {k: v for k, v in f.items() if now - at[k] <= max_age}

    def axes(self, now: float = 0.0, max_age: float | None = None) -> list[int]:
        """Every node heard (within ``max_age`` s of ``now``, if given), any frame."""
        return sorted(n for n in self.last if self._fresh(n, now, max_age))

    def status(self, node: int, now: float = 0.0, max_age: float | None = None) -> AxisStatus:
        """:class:`AxisStatus` of ``node`` from what was heard last (within ``max_age`` s of
        ``now``, if given; fields None where not heard)."""
        f = self._fresh(node, now, max_age)
        hb, dh = f.get("CTRL_HEARTBEAT"), f.get("DRIVE_HEARTBEAT")
        st, sg = f.get("CTRL_STATUS"), f.get("CTRL_SIGNALS")
        enc, cur, tm = f.get("DRIVE_ENCODER"), f.get("DRIVE_CURRENT"), f.get("CTRL_TIMING")
        cd, dd, d2 = f.get("CTRL_DIAG"), f.get("DRIVE_DIAG"), f.get("DRIVE_DIAG2")
        mode = (self._mode.get(int(st["mode"])) if st is not None
                else self.name("CTRL_HEARTBEAT", "mode", hb["mode"]) if hb is not None else None)
        counters = Counters(
            overruns=int(hb["overruns"]) if hb else None, missed_samples=int(hb["missed_samples"]) if hb else None,
            missed_cycles=int(tm["missed_cycles"]) if tm else None,
            watchdog_trips=int(dh["watchdog_trips"]) if dh else None,
            ctrl_bad_frames=int(cd["bad_length"] + cd["bad_value"]) if cd else None,
            ctrl_refused=int(cd["refused"]) if cd else None,
            drive_bad_frames=int(dd["bad_length"] + dd["bad_value"] + dd["unknown_kind"]) if dd else None,
            drive_refused_inject=int(dd["refused_inject"]) if dd else None,
            drive_stale_cmd=int(d2["stale_cmd"]) if d2 else None,
            drive_duplicate_cmd=int(d2["duplicate_cmd"]) if d2 else None)
        return AxisStatus(
            node=node, state=self.name("CTRL_HEARTBEAT", "state", hb["state"]) if hb else None, mode=mode,
            reason=self.name("CTRL_HEARTBEAT", "reason", hb["reason"]) if hb else None,
            latched=bool(hb["latched"]) if hb else False,
            w_ref_rpm=sg["w_ref"] if sg else None, w_meas_rpm=enc["speed_meas"] if enc else None,
            w_hat_rpm=st["omega_hat"] if st else None, residual_rpm=st["residual"] if st else None,
            threshold_rpm=st["threshold"] if st else None, current_a=cur["current"] if cur else None,
            i_ref_a=sg["i_ref"] if sg else None, voltage_v=sg["voltage"] if sg else None,
            drive_state=self.name("DRIVE_HEARTBEAT", "state", dh["state"]) if dh else None,
            drive_fault=self.name("DRIVE_HEARTBEAT", "fault_kind", dh["fault_kind"]) if dh else None,
            counters=counters, frames={k: dict(v) for k, v in sorted(f.items())})
