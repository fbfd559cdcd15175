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

import hashlib
import math
import struct
from dataclasses import dataclass
from typing import Any, Callable, Final

from cantools.database.can import Database, Message, Signal

_F32: Final = struct.Struct("<f")
_F64: Final = struct.Struct("<d")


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
    """Compile a cantools message, or ``None`` if it uses what we do not compile. The pair
    comes from :mod:`smofc_protocol.layouts` (rendered from the DBC, compiled with the core)
    when that holds this very source, else the source is run here."""
    sigs_t = _signals(m)
    if sigs_t is None:
        return None
    src = generate(m.name, m.length, sigs_t)
    fns = _rendered(m.name, src)
    if fns is None:
        # one namespace, as a module's: the functions find the constants the source defines
        ns: dict[str, Any] = dict(_ENV)
        exec(compile(src, f"<frame layout {m.name}>", "exec"), ns)  # noqa: S102 - our own generated code
        fns = ns[f"encode_{m.name}"], ns[f"decode_{m.name}"]
    return MessageLayout(m.name, m.frame_id, m.length, sigs_t, fns[0], fns[1], src)


def _signals(m: Message) -> tuple[SignalLayout, ...] | None:
    """The layouts of ``m``'s signals, or ``None`` if it uses what we do not compile."""
    if m.is_multiplexed() or m.is_container:
        return None
    sigs = []
    for s in m.signals:
        lay = _signal_layout(s)
        if lay is None:
            return None
        sigs.append(lay)
    return tuple(sigs)


#: what the generated source refers to beyond builtins (smofc_protocol.layouts imports the same)
_ENV: dict[str, Any] = {"Any": Any, "Final": Final, "isfinite": math.isfinite, "_F32": _F32, "_F64": _F64}


def _rendered(name: str, src: str) -> tuple[Callable[..., bytes], Callable[[bytes], Any]] | None:
    """The pair of ``name`` from :mod:`smofc_protocol.layouts` if it was rendered from ``src``
    (its sha256 recorded there), else ``None``: a DBC edited since the render still decodes
    by its own layout, only not compiled (``scripts/gen_docs.py`` renders it again)."""
    from smofc_protocol import layouts

    if layouts.DIGESTS.get(name) != hashlib.sha256(src.encode()).hexdigest():
        return None
    return getattr(layouts, f"encode_{name}"), getattr(layouts, f"decode_{name}")


def generate(name: str, length: int, sigs: tuple[SignalLayout, ...]) -> str:
    """Source of ``encode_<name>()`` and ``decode_<name>()`` for one message (and the
    module-level constants they use), typed for mypyc."""
    consts: list[str] = []
    # every value a float (an int is taken as one): mypyc then works on doubles, not objects
    params = [f"{s.name}: float" for s in sigs]
    head = f"def encode_{name}({', '.join(params)}) -> bytes:"
    if len(head) > 110:
        head = f"def encode_{name}(\n" + "".join(f"    {p},\n" for p in params) + ") -> bytes:"
    enc = [head, "    x = 0"]
    for s in sigs:
        v, mask = s.name, (1 << s.length) - 1
        enc.append(f"    if not isfinite({v}):")
        enc.append(f"        raise ValueError('{name}.{v}: ' + repr({v}) + ' is not finite')")
        if s.minimum is not None:
            enc.append(f"    if {v} < {float(s.minimum)!r}:")
            enc.append(f"        {v} = {float(s.minimum)!r}")
        if s.maximum is not None:
            enc.append(f"    if {v} > {float(s.maximum)!r}:")
            enc.append(f"        {v} = {float(s.maximum)!r}")
        r = f"r_{v}"
        if s.is_float:
            f = "_F32" if s.length == 32 else "_F64"
            enc.append(f"    x |= int.from_bytes({f}.pack(({v} - {s.offset!r}) / {s.scale!r}), 'little') << {s.start}")
            continue
        if s.integer:
            enc.append(f"    {r}: int = round({v})")
        elif isinstance(s.scale, int) and isinstance(s.offset, int):
            # cantools' LinearIntegerConversion: exact when the division is exact
            enc.append(f"    q_{v}, rem_{v} = divmod({v} - {s.offset}, {s.scale})")
            enc.append(f"    {r}: int = round(q_{v} if rem_{v} == 0 else ({v} - {s.offset}) / {s.scale})")
        else:
            enc.append(f"    {r}: int = round(({v} - {s.offset!r}) / {s.scale!r})")
        lo, hi = _raw_bounds(s)
        if not (s.minimum is not None and s.maximum is not None
                and lo <= _to_raw(s, s.minimum) and _to_raw(s, s.maximum) <= hi):
            # a range that does not fit the bits (not in this DBC): the raw value saturates too
            enc.append(f"    if {r} < {lo}:")
            enc.append(f"        {r} = {lo}")
            enc.append(f"    elif {r} > {hi}:")
            enc.append(f"        {r} = {hi}")
        enc.append(f"    x |= ({r} & {mask:#x}) << {s.start}")
    enc.append(f"    return x.to_bytes({length}, 'little')")

    # decode: raw values out of place; choices first, then finiteness and ranges, in the
    # order smofc_protocol.protocol.Codec has always counted them (a frame wrong in two ways counts once)
    dec = [f"def decode_{name}(data: bytes) -> dict[str, Any] | str:", f"    if len(data) != {length}:",
           "        return 'bad_length'", "    x = int.from_bytes(data, 'little')"]
    val = []
    for n, s in enumerate(sigs):
        r, mask = f"r{n}", (1 << s.length) - 1
        if s.is_float:
            f, nb = ("_F32", 4) if s.length == 32 else ("_F64", 8)
            dec.append(f"    {r}: float = {f}.unpack(((x >> {s.start}) & {mask:#x}).to_bytes({nb}, 'little'))[0]")
            continue
        dec.append(f"    {r} = (x >> {s.start}) & {mask:#x}")
        if s.signed:
            dec.append(f"    if {r} & {1 << (s.length - 1):#x}:")
            dec.append(f"        {r} -= {1 << s.length:#x}")
    for n, s in enumerate(sigs):
        if s.choices is not None:
            c = f"_CHOICES_{name}_{n}"
            consts.append(f"{c}: Final = frozenset({{{', '.join(str(k) for k in sorted(s.choices))}}})")
            dec.append(f"    if r{n} not in {c}:")
            dec.append("        return 'unknown_kind'")
    for n, s in enumerate(sigs):
        r = f"r{n}"
        if s.is_float:
            dec.append(f"    if not isfinite({r}):")
            dec.append("        return 'bad_value'")
        if not s.integer and not (s.is_float and s.scale == 1 and s.offset == 0):
            dec.append(f"    v{n} = {r} * {s.scale!r} + {s.offset!r}")
            r = f"v{n}"
        val.append(r)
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
    items = [f"'{s.name}': {val[n]}" for n, s in enumerate(sigs)]
    ret = "    return {" + ", ".join(items) + "}"
    if len(ret) > 118:
        ret = "    return {\n" + "".join(f"        {i},\n" for i in items) + "    }"
    dec.append(ret)
    return "\n".join(consts + (["", ""] if consts else []) + enc + ["", ""] + dec) + "\n"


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


#: the rendered module (scripts/gen_docs.py writes it, the suite checks it is current)
RENDERED = "smofc_protocol/layouts.py"


def render_module(db: Database) -> str:
    """The text of :data:`RENDERED`: the source :func:`generate` gives for every message of
    ``db`` that compiles, and the sha256 of each, so that the core's build compiles the
    DBC's layouts with it and :func:`compile_message` knows they are current."""
    parts, digests = [], []
    for m in sorted(db.messages, key=lambda m: m.name):
        sigs = _signals(m)
        if sigs is None:
            continue
        src = generate(m.name, m.length, sigs)
        parts.append(src)
        digests.append(f"    {m.name!r}: {hashlib.sha256(src.encode()).hexdigest()!r},")
    head = (
        '"""The encode and decode of every message of the DBC without multiplexing: rendered from\n'
        "smofc_protocol/imdu_template.dbc by smofc_protocol.frame_layout (``python scripts/gen_docs.py``);\n"
        "do not edit. It is compiled with the core; ``Codec`` takes a message's pair from here only\n"
        'when DIGESTS holds the sha256 of the source the DBC gives for it now."""\n\n'
        "import struct\nfrom math import isfinite\nfrom typing import Any, Final\n\n"
        '_F32: Final = struct.Struct("<f")\n_F64: Final = struct.Struct("<d")\n'
    )
    return head + "".join("\n\n" + p for p in parts) + "\n\nDIGESTS: Final = {\n" + "\n".join(digests) + "\n}\n"
