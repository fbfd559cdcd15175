"""Frame layouts compiled from the DBC at start: encode and decode without cantools.

cantools walks its signal objects and bitstruct formats on every call (~4 us warm, three
to four times that on a core that has just woken); the hot path of both nodes moves a
handful of frames per 2 ms tick. For every message without multiplexing the layout is
read once from the DBC (start bit, length, sign, scale, offset, [min|max], choices) and
a pair of functions is generated for it: physical values -> payload, and payload ->
physical values. The DBC stays the only place a layout is written; these functions are
derived from it and ``tests/test_frame_layout.py`` checks them against cantools bit for
bit on random values.

Encoding rules (cantools' own, plus one of ours):

* a value outside the signal's [min|max] is clipped to the range (``clip``; cantools
  with ``strict=True`` would raise instead, with ``strict=False`` it would wrap): the
  range limits of the hot path are the DBC's, never numbers retyped in the code;
* raw = round((value - offset) / scale), Python's round (half to even) as cantools;
* a non-finite value raises ``ValueError`` (callers check finiteness first).

Decoding gives what cantools gives with ``scaling=True, decode_choices=False``:
raw * scale + offset (an int where the signal is an integer with scale 1, offset 0).

Only little-endian integer and IEEE-float signals are compiled (all of this DBC's
non-multiplexed messages); :func:`compile_message` returns ``None`` for anything else
and the caller keeps cantools for it.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Callable

from cantools.database.can import Database, Message, Signal

_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")


@dataclass(frozen=True)
class SignalLayout:
    """One signal as the DBC defines it."""

    name: str
    start: int  #: bit position of the least significant bit (little endian)
    length: int  #: bits
    signed: bool
    is_float: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    choices: frozenset[int] | None
    integer: bool  #: decoded as int (scale 1, offset 0, not float)


@dataclass
class MessageLayout:
    """A compiled message: ``encode(**values) -> bytes`` and ``decode(data) -> dict | str``.

    ``decode`` returns the values, or one of the error kinds of
    :data:`smofc_protocol.protocol.ERROR_KINDS` ("bad_length", "unknown_kind", "bad_value") as a
    string, so the caller counts it without an exception on the hot path."""

    name: str
    frame_id: int
    length: int
    signals: tuple[SignalLayout, ...]
    encode: Callable[..., bytes]
    decode: Callable[[bytes], Any]
    source: str  #: the generated code (for the curious and for the tests)


def _signal_layout(s: Signal) -> SignalLayout | None:
    if s.byte_order != "little_endian" or s.multiplexer_ids or s.is_multiplexer:
        return None
    conv = s.conversion
    is_float = bool(conv.is_float) and s.length in (32, 64)
    if conv.is_float and not is_float:
        return None
    scale, offset = conv.scale, conv.offset
    integer = not is_float and scale == 1 and offset == 0 and isinstance(scale, int) and isinstance(offset, int)
    if s.choices and not integer:
        return None  # choices of a scaled signal: not in this DBC, left to cantools
    return SignalLayout(s.name, s.start, s.length, bool(s.is_signed), is_float, scale, offset, s.minimum, s.maximum,
                        frozenset(int(k) for k in s.choices) if s.choices else None, integer)


def compile_message(m: Message) -> MessageLayout | None:
    """Compile a cantools message, or ``None`` if it uses what we do not compile."""
    if m.is_multiplexed() or m.is_container:
        return None
    sigs = []
    for s in m.signals:
        lay = _signal_layout(s)
        if lay is None:
            return None
        sigs.append(lay)
    sigs_t = tuple(sigs)
    src, env = _generate(m.name, m.length, sigs_t)
    ns: dict[str, Any] = {}
    exec(compile(src, f"<frame layout {m.name}>", "exec"), env, ns)  # noqa: S102 - our own generated code
    return MessageLayout(m.name, m.frame_id, m.length, sigs_t, ns["encode"], ns["decode"], src)


def _generate(name: str, length: int, sigs: tuple[SignalLayout, ...]) -> tuple[str, dict[str, Any]]:
    """Source of encode() and decode() for one message, and the names it needs."""
    env: dict[str, Any] = {"_isfinite": math.isfinite, "_f32": _F32, "_f64": _F64, "_round": round}
    enc = [f"def encode({', '.join(s.name for s in sigs)}):", "    x = 0"]
    for s in sigs:
        v, mask = s.name, (1 << s.length) - 1
        enc.append(f"    if not _isfinite({v}):")
        enc.append(f"        raise ValueError('{name}.{v}: ' + repr({v}) + ' is not finite')")
        if s.minimum is not None:
            enc.append(f"    if {v} < {s.minimum!r}:")
            enc.append(f"        {v} = {s.minimum!r}")
        if s.maximum is not None:
            enc.append(f"    if {v} > {s.maximum!r}:")
            enc.append(f"        {v} = {s.maximum!r}")
        if s.is_float:
            f = "_f32" if s.length == 32 else "_f64"
            enc.append(f"    x |= int.from_bytes({f}.pack(({v} - {s.offset!r}) / {s.scale!r}), 'little') << {s.start}")
            continue
        if s.integer:
            enc.append(f"    r = _round({v})")
        elif isinstance(s.scale, int) and isinstance(s.offset, int):
            # cantools' LinearIntegerConversion: exact when the division is exact
            enc.append(f"    q, rem = divmod({v} - {s.offset}, {s.scale})")
            enc.append(f"    r = _round(q if rem == 0 else ({v} - {s.offset}) / {s.scale})")
        else:
            enc.append(f"    r = _round(({v} - {s.offset!r}) / {s.scale!r})")
        lo, hi = _raw_bounds(s)
        if not (s.minimum is not None and s.maximum is not None
                and lo <= _to_raw(s, s.minimum) and _to_raw(s, s.maximum) <= hi):
            # a range that does not fit the bits (not in this DBC): the raw value saturates too
            enc.append(f"    if r < {lo}:")
            enc.append(f"        r = {lo}")
            enc.append(f"    elif r > {hi}:")
            enc.append(f"        r = {hi}")
        enc.append(f"    x |= (r & {mask:#x}) << {s.start}")
    enc.append(f"    return x.to_bytes({length}, 'little')")

    # decode: raw values out of place; choices first, then finiteness and ranges, in the
    # order smofc_protocol.protocol.Codec has always counted them (a frame wrong in two ways counts once)
    dec = ["def decode(data):", f"    if len(data) != {length}:", "        return 'bad_length'",
           "    x = int.from_bytes(data, 'little')"]
    for n, s in enumerate(sigs):
        r, mask = f"r{n}", (1 << s.length) - 1
        if s.is_float:
            f, nb = ("_f32", 4) if s.length == 32 else ("_f64", 8)
            dec.append(f"    {r} = {f}.unpack(((x >> {s.start}) & {mask:#x}).to_bytes({nb}, 'little'))[0]")
            continue
        dec.append(f"    {r} = (x >> {s.start}) & {mask:#x}")
        if s.signed:
            dec.append(f"    if {r} & {1 << (s.length - 1):#x}:")
            dec.append(f"        {r} -= {1 << s.length:#x}")
    for n, s in enumerate(sigs):
        if s.choices is not None:
            env[f"_choices{n}"] = s.choices
            dec.append(f"    if r{n} not in _choices{n}:")
            dec.append("        return 'unknown_kind'")
    for n, s in enumerate(sigs):
        r = f"r{n}"
        if s.is_float:
            dec.append(f"    if not _isfinite({r}):")
            dec.append("        return 'bad_value'")
        if not s.integer and not (s.is_float and s.scale == 1 and s.offset == 0):
            dec.append(f"    {r} = {r} * {s.scale!r} + {s.offset!r}")
        # Half an LSB of slack, as smofc_protocol.protocol.Codec: the DBC's limits are the scaled end
        # points. A check the bits alone cannot fail is left out.
        lo, hi = _raw_bounds(s)
        if s.minimum is not None:
            bound = s.minimum - 1e-9 * abs(s.minimum) - 1e-12
            if s.is_float or lo * s.scale + s.offset < bound:
                dec.append(f"    if {r} < {bound!r}:")
                dec.append("        return 'bad_value'")
        if s.maximum is not None:
            bound = s.maximum + 1e-9 * abs(s.maximum) + 1e-12
            if s.is_float or hi * s.scale + s.offset > bound:
                dec.append(f"    if {r} > {bound!r}:")
                dec.append("        return 'bad_value'")
    dec.append("    return {" + ", ".join(f"'{s.name}': r{n}" for n, s in enumerate(sigs)) + "}")
    return "\n".join(enc + [""] + dec) + "\n", env


def _raw_bounds(s: SignalLayout) -> tuple[int, int]:
    """The raw values the signal's bits can hold."""
    if s.signed:
        return -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    return 0, (1 << s.length) - 1


def _to_raw(s: SignalLayout, value: float) -> int:
    return round((value - s.offset) / s.scale)


def compile_database(db: Database) -> dict[str, MessageLayout]:
    """Every message of a cantools database that compiles, by name."""
    out: dict[str, MessageLayout] = {}
    for m in db.messages:
        lay = compile_message(m)
        if lay is not None:
            out[m.name] = lay
    return out
