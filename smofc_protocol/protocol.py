"""The CAN protocol, read from ``smofc_protocol/imdu_template.dbc``: the only place frame layouts live.

Both sides encode and decode by message and signal name. Every message without
multiplexing is compiled from the DBC at start (:mod:`smofc_protocol.frame_layout`: no cantools on
the hot path, the same bits); the multiplexed ones (FAULT_INJECT, SPEED_REF) go through
cantools. A receive path calls :meth:`Codec.decode` (a python-can Message) or
:meth:`Codec.decode_frame` (a raw frame, :mod:`smofc_common.frameio`), which never
raise: a frame that is not ours, has the wrong length, a mux or choice value the DBC
does not define, or a value that is not finite or lies outside the DBC's [min|max] is
counted by kind in :attr:`Codec.errors` and returns ``None``.

Encoding clips each value to the DBC's [min|max] (``Codec.pack``, and ``encode`` with
``strict=False``): the range limits of the hot path are the DBC's, written nowhere else;
``strict=True`` (tools) refuses a value out of range instead.

FAULT_INJECT and SPEED_REF carry more parameters than one frame holds: frame 0 (the
header) names the kind or profile and ``n_params``; frames 1..n carry one IEEE float
each; all share a 4-bit ``token``. :func:`multiframe` builds such a sequence and
:class:`Assembler` puts it back together.
"""

from __future__ import annotations

import functools
import math
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import can
import cantools

from smofc_protocol.addressing import (ALL_NODES, BROADCAST, MAX_NODE, NODE_OR_ALL, TEMPLATE_PATH,
                                      addressing, base_of, check_node, node_of)
from smofc_protocol.frame_layout import MessageLayout, compile_database
from smofc_common.frameio import F_EXT, NOT_DATA, message_flags

#: the one source of every layout (smofc_protocol.addressing renders the DBC of N nodes from it)
DBC_PATH = TEMPLATE_PATH

#: Error kinds counted by :meth:`Codec.decode`.
ERROR_KINDS = ("unknown_id", "unknown_node", "extended", "bad_length", "bad_mux", "unknown_kind", "bad_value",
               "protocol_mismatch", "node_mismatch")


def load_dbc(path: str | Path = DBC_PATH) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(path))
    if not isinstance(db, cantools.database.can.Database):
        raise TypeError(f"{path}: not a CAN database")
    return db


@functools.lru_cache(maxsize=None)
def choice_names(message: str, signal: str) -> tuple[str, ...]:
    """A signal's value table from the DBC as names by code (codes 0 .. n-1): the one place
    wire enums (states, reasons, modes) are written; the code names its members."""
    sig = _dbc().get_message_by_name(message).get_signal_by_name(signal)
    table = {int(k): str(v) for k, v in (sig.choices or {}).items()}
    if sorted(table) != list(range(len(table))):
        raise ValueError(f"{message}.{signal}: value table {table} is not 0 .. n-1")
    return tuple(table[i] for i in range(len(table)))


def enum_codes(message: str, signal: str, *names: str) -> tuple[int, ...]:
    """The DBC's codes of ``names`` in ``message.signal``'s value table (a KeyError-like
    ValueError names a missing one)."""
    table = choice_names(message, signal)
    try:
        return tuple(table.index(n) for n in names)
    except ValueError as exc:
        raise ValueError(f"{message}.{signal}: {exc} (table: {table})") from None


@functools.lru_cache(maxsize=None)
def flag_bits(message: str, signal: str) -> dict[str, int]:
    """A bit-field signal's bits from its DBC comment ("bit 0 name, bit 1 name, ..."):
    name -> mask. The comment is the one place the bits are written."""
    import re

    comment = _dbc().get_message_by_name(message).get_signal_by_name(signal).comment or ""
    bits = {m.group(2).strip(): 1 << int(m.group(1)) for m in re.finditer(r"bit (\d+) ([^,;]+)", comment)}
    if not bits:
        raise ValueError(f"{message}.{signal}: no 'bit N name' in its DBC comment")
    return bits


def flag_masks(message: str, signal: str, *names: str) -> tuple[int, ...]:
    """The masks of ``names`` among ``message.signal``'s bits (flag_bits); a missing name
    is a ValueError naming the bits there are."""
    bits = flag_bits(message, signal)
    missing = [n for n in names if n not in bits]
    if missing:
        raise ValueError(f"{message}.{signal}: no bit named {missing} (bits: {list(bits)})")
    return tuple(bits[n] for n in names)


@functools.lru_cache(maxsize=None)
def cycle_time_s(message: str) -> float:
    """A periodic frame's period from the DBC (its GenMsgCycleTime, ms), s: the one place
    the heartbeats' and status frames' rates are written."""
    m = _dbc().get_message_by_name(message)
    attr = m.dbc.attributes.get("GenMsgCycleTime") if m.dbc else None
    if attr is None or not attr.value:
        raise ValueError(f"{message}: no GenMsgCycleTime in the DBC")
    return float(attr.value) / 1000.0


@functools.lru_cache(maxsize=1)
def _dbc() -> cantools.database.can.Database:
    return load_dbc()


def _version() -> int:
    """The protocol version: the number at the end of the DBC's VERSION ("smofc-imdu 2")."""
    v = str(_dbc().version or "").split()
    if not v or not v[-1].isdigit():
        raise ValueError(f"{DBC_PATH}: VERSION {_dbc().version!r} does not end in a number")
    return int(v[-1])


#: the version carried in every heartbeat (``protocol``); another one is not ours
PROTOCOL_VERSION = _version()
#: listen to every node (tools): ``Codec(listen=EVERY_NODE)``
EVERY_NODE = tuple(range(1, MAX_NODE + 1))


@dataclass(frozen=True)
class _Limits:
    lo: float
    hi: float


class Codec:
    """Encode and decode frames of the IMDU DBC as one node, counting what it refuses.

    ``node`` is the node this codec speaks as: ``ids[name]`` is ``base + node`` for a
    per-node message (smofc_protocol.addressing), the base for a broadcast one. ``listen``
    are the nodes whose frames it decodes (default: its own; :data:`EVERY_NODE` for a tool
    that watches the whole bus); the caller reads a frame's node from its ID
    (:func:`node_of`). A frame of a known function from a node not listened to is counted
    as ``unknown_node``, an extended frame as ``extended``; both are ignored."""

    def __init__(self, accept: set[str] | None = None, node: int = 1, listen: tuple[int, ...] | None = None,
                 path: str | Path = DBC_PATH):
        self.db = load_dbc(path)
        self.node = check_node(node)
        self.listen = tuple(check_node(n) for n in (listen if listen is not None else (node,)))
        self.version = PROTOCOL_VERSION
        self.by_name = {m.name: m for m in self.db.messages}
        self.addressing = {m.name: addressing(m) for m in self.db.messages}
        self.bases = {m.name: m.frame_id for m in self.db.messages}
        #: names this node consumes; frames on other known IDs are ignored uncounted
        self.accept = set(accept) if accept is not None else set(self.by_name)
        self.errors: Counter[str] = Counter()
        #: frames decoded and handed on, by message name (with ``errors``: every frame
        #: on a consumed ID is counted exactly once)
        self.decoded: Counter[str] = Counter()
        self._limits = {
            m.name: {s.name: _Limits(s.minimum, s.maximum) for s in m.signals
                     if s.minimum is not None and s.maximum is not None}
            for m in self.db.messages
        }
        self._choices = {
            m.name: {s.name: set(s.choices) for s in m.signals if s.choices} for m in self.db.messages
        }
        #: this node's ID of each message, and the message on each of them
        self.ids = {name: self.frame_id(name, self.node) for name in self.by_name}
        self.by_id = {self.ids[m.name]: m for m in self.db.messages}
        #: compiled layouts of the messages without multiplexing (smofc_protocol.frame_layout)
        self.layouts: dict[str, MessageLayout] = compile_database(self.db)
        #: messages that carry the sender's identity (the heartbeats): stamped on encode, checked on decode
        self._stamped = {m.name for m in self.db.messages
                         if {"node", "protocol"} <= {s.name for s in m.signals}}
        #: frame id -> (name, compiled decode or None, consumed?) for the receive path
        self._rx: dict[int, tuple[str, Any, bool]] = {}
        for m in self.db.messages:
            entry = (m.name, self.layouts[m.name].decode if m.name in self.layouts else None, m.name in self.accept)
            for aid in self._rx_ids(m.name, self.listen):
                self._rx[aid] = entry
        self.accept_ids = {aid for aid, (name, _, consumed) in self._rx.items() if consumed}
        self._per_node_bases = {self.bases[n] for n, a in self.addressing.items() if a != BROADCAST}

    def frame_id(self, name: str, node: int) -> int:
        """The ID of ``name`` to or from ``node`` (0: to all, for a message that may go to all)."""
        a, base = self.addressing[name], self.bases[name]
        if a == BROADCAST:
            return base
        if node == ALL_NODES and a == NODE_OR_ALL:
            return base
        return base + check_node(node)

    def _rx_ids(self, name: str, nodes: tuple[int, ...]) -> list[int]:
        a, base = self.addressing[name], self.bases[name]
        if a == BROADCAST:
            return [base]
        return ([base] if a == NODE_OR_ALL else []) + [base + n for n in nodes]

    def can_filters(self) -> list[dict[str, Any]]:
        """python-can filters for the IDs this node consumes (kernel filters on SocketCAN,
        sender-side on the local bus): the node is not woken for anything else."""
        return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(self.accept_ids)]

    def message(self, name: str) -> cantools.database.can.Message:
        return self.by_name[name]

    def pack(self, name: str, **values: Any) -> bytes:
        """The payload of ``name`` with each value clipped to the DBC's range (compiled
        messages; a non-finite value raises ValueError)."""
        if name in self._stamped:
            values.setdefault("node", self.node)
            values.setdefault("protocol", self.version)
        return self.layouts[name].encode(**values)

    def encode(self, name: str, strict: bool = True, to: int | None = None, **values: Any) -> can.Message:
        """A python-can Message, on this node's ID or on ``to``'s (0: to all). ``strict=True``
        refuses a value outside the DBC's range (ValueError naming signal, value and range);
        ``strict=False`` clips it."""
        m = self.by_name[name]
        if name in self._stamped:
            values.setdefault("node", self.node)
            values.setdefault("protocol", self.version)
        lay = self.layouts.get(name)
        if lay is None:
            data = m.encode(values, scaling=True, padding=False, strict=strict)
        else:
            if strict:
                self._check_range(name, values)
            data = lay.encode(**values)
        aid = self.ids[name] if to is None else self.frame_id(name, to)
        return can.Message(arbitration_id=aid, data=data, is_extended_id=False)

    def _check_range(self, name: str, values: dict[str, Any]) -> None:
        for sig, v in values.items():
            b = self._limits[name].get(sig)
            if b is not None and not (b.lo <= v <= b.hi):
                raise ValueError(f"{name}.{sig}: {v!r} is out of range (allowed: {b.lo} .. {b.hi})")

    def name_of(self, arbitration_id: int) -> str | None:
        """The message a standard frame of this ID would decode as (None: not one we read)."""
        entry = self._rx.get(arbitration_id)
        return entry[0] if entry is not None and entry[2] else None

    def decode(self, msg: can.Message) -> tuple[str, dict[str, Any]] | None:
        """(message name, signal values) or ``None`` (counted) for a frame we refuse."""
        return self.decode_frame(msg.arbitration_id, bytes(msg.data), message_flags(msg))

    def decode_frame(self, arbitration_id: int, data: bytes, flags: int = 0) -> tuple[str, dict[str, Any]] | None:
        """:meth:`decode` of a raw frame (:mod:`smofc_common.frameio`)."""
        if flags & NOT_DATA:
            if flags & F_EXT:
                self.errors["extended"] += 1  # none of ours: all standard 11-bit IDs
            elif arbitration_id in self.accept_ids:
                self.errors["bad_length"] += 1
            return None
        entry = self._rx.get(arbitration_id)
        if entry is None:
            known = base_of(arbitration_id) in self._per_node_bases and node_of(arbitration_id)
            self.errors["unknown_node" if known else "unknown_id"] += 1
            return None
        name, fast, consumed = entry
        if not consumed:
            return None
        if fast is not None:
            values = fast(data)
            if values.__class__ is str:
                self.errors[values] += 1
                return None
            if name in self._stamped and not self._identity_ok(arbitration_id, values):
                return None
            self.decoded[name] += 1
            return name, values
        return self._decode_cantools(name, data)

    def _identity_ok(self, arbitration_id: int, values: dict[str, Any]) -> bool:
        """A heartbeat speaks our protocol version and names the node of its ID (else counted)."""
        if values["protocol"] != self.version:
            self.errors["protocol_mismatch"] += 1
            return False
        if values["node"] != node_of(arbitration_id):
            self.errors["node_mismatch"] += 1
            return False
        return True

    def _decode_cantools(self, name: str, data: bytes) -> tuple[str, dict[str, Any]] | None:
        m = self.by_name[name]
        if len(data) != m.length:
            self.errors["bad_length"] += 1
            return None
        try:
            values = cast(dict[str, Any], m.decode(data, decode_choices=False, scaling=True))
        except Exception:  # noqa: BLE001 - cantools raises several kinds for bad mux ids
            self.errors["bad_mux"] += 1
            return None
        ch = self._choices[m.name]
        for sig, allowed in ch.items():
            if sig in values and values[sig] not in allowed:
                self.errors["unknown_kind"] += 1
                return None
        lim = self._limits[m.name]
        for sig, v in values.items():
            if isinstance(v, float) and not math.isfinite(v):
                self.errors["bad_value"] += 1
                return None
            b = lim.get(sig)
            # Half an LSB of slack: the DBC's limits are the scaled end points.
            if b is not None and not (b.lo - 1e-9 * abs(b.lo) - 1e-12 <= v <= b.hi + 1e-9 * abs(b.hi) + 1e-12):
                self.errors["bad_value"] += 1
                return None
        self.decoded[m.name] += 1
        return m.name, values

    def limits(self, message: str, signal: str) -> tuple[float, float]:
        """The DBC's [min|max] of a signal."""
        b = self._limits[message][signal]
        return b.lo, b.hi

    def counts(self) -> dict[str, dict[str, int]]:
        """What this codec has seen: errors by kind and decoded frames by name."""
        return {"codec_errors": dict(self.errors), "decoded": dict(self.decoded)}

    def choices(self, message: str, signal: str) -> dict[int, str]:
        sig = self.by_name[message].get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def choice_code(self, message: str, signal: str, name: str) -> int:
        for k, v in self.choices(message, signal).items():
            if v == name:
                return k
        raise KeyError(f"{message}.{signal} has no value {name!r}")


def multiframe(
    codec: Codec, message: str, token: int, header: dict[str, Any], params: list[float]
) -> list[can.Message]:
    """Frames of one FAULT_INJECT / SPEED_REF request: a header and one frame per parameter."""
    tok = token & 0xF
    frames = [codec.encode(message, frame=0, token=tok, n_params=len(params), **header)]
    for n, value in enumerate(params, start=1):
        param: dict[str, Any] = {f"param{n}": float(value)}
        frames.append(codec.encode(message, frame=n, token=tok, **param))
    return frames


class Assembler:
    """Collects the frames of one multi-frame request (see :func:`multiframe`).

    A header opens a request; parameter frames with its token fill it; the request is
    returned when complete. A parameter frame with another token, or one that arrives
    with no open request, is counted in ``orphans``; a header that replaces an
    unfinished request counts that request in ``incomplete``.
    """

    def __init__(self) -> None:
        self._header: dict[str, Any] | None = None
        self._params: dict[int, float] = {}
        self.orphans = 0
        self.incomplete = 0

    def feed(self, values: dict[str, Any]) -> tuple[dict[str, Any], list[float]] | None:
        n = values["frame"]
        if n == 0:
            if self._header is not None:
                self.incomplete += 1
            self._header, self._params = values, {}
        else:
            h = self._header
            if h is None or values["token"] != h["token"] or n > h["n_params"]:
                self.orphans += 1
                return None
            # IEEE single precision on the wire: keep the 7 significant digits it carries.
            self._params[n] = float(f"{values[f'param{n}']:.7g}")
        h = self._header
        if h is not None and len(self._params) == h["n_params"]:
            self._header = None
            return h, [self._params[k] for k in range(1, h["n_params"] + 1)]
        return None


def bus_counters(bus: can.BusABC) -> dict[str, int]:
    """The transport's own counters where it keeps them (localbus: dropped, filtered and
    malformed frames); empty for interfaces without them."""
    return {k: getattr(bus, k) for k in ("tx_dropped", "tx_filtered", "rx_malformed") if hasattr(bus, k)}


def frames_for(bus: can.BusABC, codec: Codec, seconds: float) -> Iterator[tuple[str, dict[str, Any]]]:
    """The decoded frames a tool hears on ``bus`` within ``seconds`` (refused ones skipped;
    :func:`node_frames_for` for the node of each)."""
    for name, _node, values in node_frames_for(bus, codec, seconds):
        yield name, values


def node_frames_for(bus: can.BusABC, codec: Codec, seconds: float) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(name, node, values) of the frames a tool hears on ``bus`` within ``seconds`` (node 0:
    a broadcast)."""
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is None:
            return
        d = codec.decode(msg)
        if d is not None:
            aid = msg.arbitration_id
            yield d[0], (node_of(aid) if codec.addressing[d[0]] != BROADCAST else ALL_NODES), d[1]
