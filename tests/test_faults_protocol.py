"""Fault models and the DBC codec, in process."""

from __future__ import annotations

import math
import struct

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hw.faults import FAULT_CODES, FAULT_KINDS, FaultError, SensorFaultChannel, incipient_offset, make_fault
from smofc_protocol.protocol import Assembler, Codec, multiframe

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep


def test_incipient_is_the_solution_of_eq3():
    """dF/dt = Sf F + U with F(0) = 0: check the ODE by finite differences."""
    sf, u = 0.3, 1.0
    for tau in (0.5, 2.0, 4.0):
        h = 1e-5
        dfdt = (incipient_offset(sf, u, tau + h) - incipient_offset(sf, u, tau - h)) / (2 * h)
        assert dfdt == pytest.approx(sf * incipient_offset(sf, u, tau) + u, rel=1e-6)
    assert incipient_offset(sf, u, 0.0) == 0.0
    # the ideal detection delay (hw/faults.py, incipient's u) ln(1 + thr Sf / U) / Sf = 4.08 s at thr 8 rpm
    delay = math.log(1 + 8 * sf / u) / sf
    assert incipient_offset(sf, u, delay) == pytest.approx(8.0)


def test_each_kind_acts_on_the_reading():
    def run(kind, params, w=lambda t: 100.0):
        ch = SensorFaultChannel(seed=3)
        ch.schedule(make_fault(kind, params, start=1.0))
        return [ch.apply(k * 0.002, w(k * 0.002)) for k in range(1500)]

    before = slice(0, 499)
    out = run("abrupt", {})
    assert all(x == 100.0 for x in out[before]) and all(x == 0.0 for x in out[500:])
    assert all(x == 150.0 for x in run("abrupt", {"magnitude_rpm": 50.0})[500:])
    assert run("drift", {"rate_rpm_s": 10.0})[1000] == pytest.approx(110.0)
    assert all(x == 50.0 for x in run("gain", {"g": 0.5})[500:])
    noisy = run("noise", {"rms_rpm": 5.0})[500:]
    mean = sum(noisy) / len(noisy)
    sd = math.sqrt(sum((x - mean) ** 2 for x in noisy) / len(noisy))
    assert sd == pytest.approx(5.0, rel=0.15) and mean == pytest.approx(100.0, abs=1.0)
    stuck = run("stuck", {}, w=lambda t: 100.0 * t)
    assert stuck[499] == pytest.approx(99.8) and set(stuck[500:]) == {stuck[500]}
    inter = run("intermittent", {"magnitude_rpm": 30.0, "on_s": 0.1, "off_s": 0.1, "seed": 7})[500:]
    assert set(inter) == {100.0, 130.0}
    toggles = sum(1 for a, b in zip(inter, inter[1:]) if a != b)
    assert toggles >= 4  # 2 s of 0.1 s mean bursts and gaps: ~20 expected
    assert run("intermittent", {"magnitude_rpm": 30.0, "on_s": 0.1, "off_s": 0.1, "seed": 7})[500:] == inter


def test_clear_and_delayed_replacement():
    ch = SensorFaultChannel()
    ch.schedule(make_fault("abrupt", {}, start=0.0))
    assert ch.apply(0.1, 100.0) == 0.0 and ch.kind_code == 1
    ch.schedule(make_fault("clear", {}, start=0.5))
    assert ch.apply(0.2, 100.0) == 0.0  # the clear is pending
    assert ch.apply(0.5, 100.0) == 100.0 and ch.kind_code == 0


@pytest.mark.parametrize(
    "kind,params,needle",
    [
        ("bogus", {}, "not a fault kind"),
        ("incipient", {"slope": 0.0, "u": 1.0}, "incipient.slope: 0.0 is out of range"),
        ("incipient", {"slope": 0.3}, "incipient.u: missing"),
        ("gain", {"g": float("nan")}, "gain.g: nan is out of range"),
        ("noise", {"rms_rpm": 1.0, "x": 2}, "noise.x: unknown parameter"),
        ("noise", {"rms": 1.0}, "noise.rms: renamed (allowed: rms_rpm, the same value)"),
        ("intermittent", {"magnitude_rpm": 1, "on_s": 1, "off_s": 1, "seed": 1.5},
         "intermittent.seed: 1.5 is out of range"),
    ],
)
def test_bad_fault_requests_name_the_parameter(kind, params, needle):
    with pytest.raises(FaultError) as e:
        make_fault(kind, params)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_every_kind_has_a_dbc_code():
    codec = Codec()
    assert codec.choices("FAULT_INJECT", "kind") == {c: n for n, c in FAULT_CODES.items()}
    assert set(FAULT_CODES) == set(FAULT_KINDS)


def test_multiframe_roundtrip():
    codec = Codec()
    frames = multiframe(codec, "FAULT_INJECT", 5, {"kind": 3, "delay": 2.5}, [30.0, 0.1, 0.2, 7])
    asm = Assembler()
    results = [asm.feed(codec.decode(f)[1]) for f in frames]
    assert results[:-1] == [None] * 4
    header, params = results[-1]
    assert header["kind"] == 3 and header["delay"] == pytest.approx(2.5) and params == [30.0, 0.1, 0.2, 7.0]
    # a parameter frame of another request is an orphan, not a parameter
    asm.feed(codec.decode(frames[0])[1])
    stray = codec.encode("FAULT_INJECT", frame=1, token=6, param1=1.0)
    assert asm.feed(codec.decode(stray)[1]) is None and asm.orphans == 1


def _raw(codec: Codec, name: str, data: bytes) -> can.Message:
    return can.Message(arbitration_id=codec.ids[name], data=data, is_extended_id=False)


def test_decode_counts_every_kind_of_bad_frame():
    c = Codec()
    assert c.decode(_raw(c, "SYNC", b"\x01")) is None and c.errors["bad_length"] == 1
    # 24-bit raw voltage 150000 mV = 150 V, outside the DBC's [-100|100]
    assert c.decode(_raw(c, "VOLTAGE_CMD", (150000).to_bytes(3, "little") + b"\x00\x00\x01")) is None
    assert c.errors["bad_value"] == 1
    nan = b"\x01\x00\x00\x00" + struct.pack("<f", float("nan"))
    assert c.decode(_raw(c, "FAULT_INJECT", nan)) is None and c.errors["bad_value"] == 2
    assert c.decode(_raw(c, "FAULT_INJECT", b"\x0f" + bytes(7))) is None and c.errors["bad_mux"] == 1
    assert c.decode(_raw(c, "FAULT_INJECT", b"\x00\x63" + bytes(6))) is None  # kind 99
    assert c.errors["unknown_kind"] == 1
    assert c.decode(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False)) is None
    assert c.errors["unknown_id"] == 1
    good = c.encode("VOLTAGE_CMD", voltage=-3.25, counter=9, enable=1)
    name, v = c.decode(good)
    assert name == "VOLTAGE_CMD" and v["voltage"] == pytest.approx(-3.25) and v["enable"] == 1


def test_resolution_is_finer_than_sensor_noise():
    """The issue: speed <= 0.01 rpm, current <= 1 mA, voltage <= 1 mV."""
    c = Codec()
    sig = lambda m, s: c.message(m).get_signal_by_name(s)  # noqa: E731
    assert sig("DRIVE_ENCODER", "speed_meas").scale <= 0.01
    assert sig("DRIVE_TRUTH", "speed_true").scale <= 0.01
    assert sig("CTRL_STATUS", "omega_hat").scale <= 0.01
    assert sig("DRIVE_CURRENT", "current").scale <= 0.001
    assert sig("DRIVE_CURRENT", "voltage_applied").scale <= 0.001
    assert sig("VOLTAGE_CMD", "voltage").scale <= 0.001
    assert all(m.length <= 8 for m in c.db.messages)
    ids = {m.name: m.frame_id for m in c.db.messages}
    assert min(ids, key=ids.get) == "SYNC"
    assert c.message("DRIVE_TRUTH").dbc.attributes["SimulationOnly"].value == 1


_SHARED = Codec()


@settings(max_examples=3000, deadline=None)
@given(arb=st.integers(0, 0x7FF), data=st.binary(min_size=0, max_size=8), ext=st.booleans())
def test_decode_never_raises_and_never_returns_a_non_finite_value(arb, data, ext):
    c = _SHARED
    c.errors.clear()
    msg = can.Message(arbitration_id=arb, data=data, is_extended_id=ext)
    out = c.decode(msg)
    if out is None:
        assert sum(c.errors.values()) <= 1
        return
    name, values = out
    for s in c.message(name).signals:
        if s.name in values:
            v = values[s.name]
            assert math.isfinite(v) and s.minimum - 1e-6 <= v <= s.maximum + 1e-6


def test_the_protocol_and_fault_tables_of_the_docs_are_generated_from_the_dbc_and_the_fault_table():
    """scripts/gen_docs.py --check (the docs' protocol, fault, config and CLI references:
    tests/test_docs.py checks that it can fail)."""
    import subprocess
    import sys

    from tests.support.common import ROOT

    r = subprocess.run([sys.executable, "scripts/gen_docs.py", "--check"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
