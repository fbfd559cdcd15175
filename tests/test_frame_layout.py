"""The layouts compiled from the DBC agree with cantools bit for bit (smofc_protocol/frame_layout.py),
and the ones the codec runs are the rendered module's (smofc_protocol/layouts.py, compiled with the core)."""

from __future__ import annotations

import hashlib
import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smofc_protocol import frame_layout, layouts
from smofc_protocol.frame_layout import compile_message
from smofc_protocol.protocol import Codec

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec()
COMPILED = sorted(CODEC.layouts)
OURS, THEIRS = Codec(), Codec()  # counters cleared per example


def test_every_message_without_multiplexing_is_compiled():
    plain = {m.name for m in CODEC.db.messages if not m.is_multiplexed()}
    assert set(COMPILED) == plain
    # the multiplexed ones stay on cantools
    assert compile_message(CODEC.by_name["FAULT_INJECT"]) is None
    assert compile_message(CODEC.by_name["SPEED_REF"]) is None


def test_the_codec_runs_the_rendered_pairs_and_a_stale_render_is_not_run(monkeypatch):
    """Every compiled message's encode and decode are smofc_protocol.layouts' (so the checks
    against cantools below test what the daemon and the drive run, compiled in the suite);
    a message whose render is not the source the DBC gives now runs that source instead."""
    for name, lay in CODEC.layouts.items():
        assert lay.encode is getattr(layouts, f"encode_{name}"), name
        assert lay.decode is getattr(layouts, f"decode_{name}"), name
        assert layouts.DIGESTS[name] == hashlib.sha256(lay.source.encode()).hexdigest(), name
    # every render stale: each message runs its own source, with the same results
    monkeypatch.setattr(layouts, "DIGESTS", {})
    rng = random.Random(5)
    for name in COMPILED:
        m, ours = CODEC.by_name[name], CODEC.layouts[name]
        stale = compile_message(m)
        assert stale.encode is not ours.encode and stale.decode is not ours.decode, name
        for _ in range(200):
            values = {s.name: rng.uniform(s.minimum, s.maximum) if s.scale != 1 or s.is_float
                      else rng.randint(int(s.minimum), int(s.maximum)) for s in m.signals}
            assert stale.encode(**values) == ours.encode(**values), (name, values)
            data = bytes(rng.getrandbits(8) for _ in range(m.length))
            assert stale.decode(data) == ours.decode(data), (name, data)
    # the module is what the DBC renders (scripts/gen_docs.py --check says so too)
    assert frame_layout.render_module(CODEC.db) == (ROOT / frame_layout.RENDERED).read_text()


def _value_for(sig, draw):
    """Anything a caller might hand over: in range, beyond it, on its edges, on an LSB."""
    lo, hi = sig.minimum, sig.maximum
    span = hi - lo
    return draw(st.one_of(
        st.floats(lo, hi, allow_nan=False),
        st.floats(lo - 2 * span - 1, hi + 2 * span + 1, allow_nan=False),
        st.sampled_from([lo, hi, 0.0, -0.0]),
        # exact multiples of the scale plus half an LSB: where rounding shows
        st.integers(int(lo / sig.scale) - 2, int(hi / sig.scale) + 2).map(lambda r: r * sig.scale + sig.scale / 2),
        st.integers(int(lo) - 3, int(hi) + 3),
    ))


@st.composite
def message_values(draw):
    name = draw(st.sampled_from(COMPILED))
    m = CODEC.by_name[name]
    values = {s.name: _value_for(s, draw) for s in m.signals}
    if {"node", "protocol"} <= set(values) and draw(st.booleans()):
        # a heartbeat names its sender: mostly our own, else refused (node_mismatch, protocol_mismatch)
        values.update(node=CODEC.node, protocol=CODEC.version)
    return name, values


def _clip(m, values):
    return {k: min(max(v, m.get_signal_by_name(k).minimum), m.get_signal_by_name(k).maximum) for k, v in values.items()}


@settings(max_examples=1500, deadline=None)
@given(message_values())
def test_encode_is_cantools_on_the_value_clipped_to_the_dbc_range(mv):
    name, values = mv
    m = CODEC.by_name[name]
    ours = CODEC.layouts[name].encode(**values)
    theirs = m.encode(_clip(m, values), scaling=True, padding=False, strict=True)
    assert ours == theirs, (name, values)


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from(COMPILED), st.data())
def test_decode_is_cantools_with_the_codec_checks_on_random_payloads(name, data):
    m = CODEC.by_name[name]
    payload = data.draw(st.one_of(st.binary(min_size=m.length, max_size=m.length), st.binary(max_size=9)))
    a, b = OURS, THEIRS
    for c in (a, b):
        c.errors.clear()
        c.decoded.clear()
    ours = a.decode_frame(CODEC.ids[name], payload)
    theirs = b._decode_cantools(name, payload)  # the cantools path every frame took before
    if ours is None and theirs is not None and name in a._stamped:
        # the compiled path also checks the sender's identity a heartbeat carries
        assert (theirs[1]["protocol"], theirs[1]["node"]) != (a.version, a.node)
        assert sum(a.errors.values()) == 1 and set(a.errors) <= {"protocol_mismatch", "node_mismatch"}
        return
    assert ours == theirs
    assert dict(a.errors) == dict(b.errors) and dict(a.decoded) == dict(b.decoded)
    if ours is not None:
        for k, v in ours[1].items():
            assert type(v) is type(theirs[1][k]), k  # int stays int, float stays float


@settings(max_examples=300, deadline=None)
@given(message_values())
def test_encode_then_decode_is_the_value_to_half_an_lsb(mv):
    name, values = mv
    m = CODEC.by_name[name]
    got = CODEC.decode_frame(CODEC.ids[name], CODEC.pack(name, **values))
    if got is None:  # a choice signal given a value the DBC has no name for, or another sender's heartbeat
        clipped = {s.name: round(min(max(values[s.name], s.minimum), s.maximum)) for s in m.signals}
        assert any(s.choices and clipped[s.name] not in s.choices for s in m.signals) or (
            name in CODEC._stamped and (clipped["node"], clipped["protocol"]) != (CODEC.node, CODEC.version))
        return
    for s in m.signals:
        want = min(max(values[s.name], s.minimum), s.maximum)
        assert abs(got[1][s.name] - want) <= s.scale / 2 + 1e-9 * abs(want), s.name


def test_non_finite_values_are_refused_not_encoded():
    for v in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="VOLTAGE_CMD.voltage"):
            CODEC.pack("VOLTAGE_CMD", voltage=v, counter=1, enable=1)


def test_strict_encode_names_the_signal_the_value_and_the_range():
    with pytest.raises(ValueError, match=r"VOLTAGE_CMD.voltage: 150.0 is out of range \(allowed: -100(\.0)? .. 100"):
        CODEC.encode("VOLTAGE_CMD", voltage=150.0, counter=1, enable=1)
    # not strict: clipped to the DBC's range
    assert (
        CODEC.decode(CODEC.encode("VOLTAGE_CMD", strict=False, voltage=150.0, counter=1, enable=1))[1]["voltage"]
        == 100.0
    )
