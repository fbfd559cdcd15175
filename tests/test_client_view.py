"""The client's decoding (smofc/client/view.py) and its request checks (requests.py),
without a bus: frames encoded by the protocol's codec in, records out. The same code
decodes for the blocking client, the asyncio client and the CLI tools."""

from __future__ import annotations

import dataclasses

import pytest

from smofc.client import BadParameter
from smofc.client import requests as rq
from smofc.client.view import CONSUMED, GONE_S, BusView, SampleQueue, can_filters
from smofc_localbus.bus import compile_filters, matches
from smofc_protocol.protocol import PROTOCOL_VERSION, Codec

pytestmark = pytest.mark.lockstep

C = Codec()


def _feed(view: BusView, name: str, node: int = 1, t: float = 0.0, **values) -> None:
    if name.endswith("HEARTBEAT"):
        values["node"] = node  # a heartbeat names its sender's node (checked on decode)
    view.feed(1000.0 + t, C.frame_id(name, node), 0, C.pack(name, **values), t)


def _tick(view, node, counter, signals=True, mode=0, t=0.0):
    _feed(view, "CTRL_STATUS", node, t, mode=mode, omega_hat=100.0, residual=1.5, threshold=8.0, counter=counter)
    if signals:
        _feed(view, "CTRL_SIGNALS", node, t, w_ref=100.0, i_ref=0.25, voltage=1.2, rls_r=1.03)


def test_a_tick_is_one_sample_of_its_status_and_signals():
    view = BusView()
    q = SampleQueue(None, 100)
    view.queues.append(q)
    _tick(view, 2, 7, t=0.002)
    assert len(q.items) == 1  # complete at its CTRL_SIGNALS
    s = q.items[0]
    assert (s.node, s.counter, s.mode, s.t) == (2, 7, "SENSOR", 1000.002)
    # the DBC's resolutions: 0.01 rpm, 0.1 rpm, 0.001 A and V, 0.01 ohm
    assert s.w_hat_rpm == pytest.approx(100.0, abs=0.01) and s.residual_rpm == pytest.approx(1.5, abs=0.1)
    assert s.w_ref_rpm == pytest.approx(100.0, abs=0.01) and s.i_ref_a == pytest.approx(0.25, abs=1e-3)
    assert s.voltage_v == pytest.approx(1.2, abs=1e-3) and s.rls_r_ohm == pytest.approx(1.03, abs=0.01)
    # a tick without samples sends CTRL_STATUS alone: a sample without signals, at the next status
    _tick(view, 2, 8, signals=False, mode=1)
    assert len(q.items) == 1
    _tick(view, 2, 9)
    assert [(x.counter, x.mode, x.w_ref_rpm) for x in q.items][1:] == [(8, "ESTIMATED", None), (9, "SENSOR", 100.0)]
    # a CTRL_SIGNALS with no status before it is not half a sample
    _feed(view, "CTRL_SIGNALS", 2, w_ref=1.0, i_ref=0.0, voltage=0.0, rls_r=0.0)
    assert len(q.items) == 3 and view.orphan_signals == 1


def test_a_stream_of_one_node_sees_that_node_only():
    view = BusView()
    q1, q3 = SampleQueue(1, 100), SampleQueue(3, 100)
    view.queues += [q1, q3]
    for k in range(5):
        for n in (1, 2, 3):
            _tick(view, n, k)
    assert {s.node for s in q1.items} == {1} and {s.node for s in q3.items} == {3}
    assert len(q1.items) == len(q3.items) == 5


def test_gaps_overflow_and_restarts_are_counted_apart():
    q = SampleQueue(None, 3)
    view = BusView()
    view.queues.append(q)
    for c in (65533, 65534, 65535, 0, 1, 3):  # the 16-bit counter wraps; 2 is missing
        _tick(view, 1, c)
    assert (q.gaps, q.restarts) == (1, 0)
    assert q.overflow == 3 and [s.counter for s in q.items] == [0, 1, 3]  # the oldest went
    _tick(view, 1, 30000)  # a controller started again: a new sequence, not 29,996 losses
    assert (q.gaps, q.restarts, q.received) == (1, 1, 7)
    # status_decimation 5: steps of 5 are no loss, a step of 15 is two
    d = SampleQueue(None, 100)
    v2 = BusView()
    v2.queues.append(d)
    for c in (100, 105, 110, 125, 130):
        _tick(v2, 4, c)
    assert d.gaps == 2 and d.losses().received == 5


def test_the_status_of_an_axis_is_every_frame_of_its_node():
    view = BusView()
    _feed(view, "CTRL_HEARTBEAT", 3, state=3, mode=2, overruns=4, missed_samples=9, reason=5, latched=1)
    _feed(view, "DRIVE_HEARTBEAT", 3, state=3, error_flags=0, watchdog_trips=2, fault_kind=1, uptime=12.5)
    _tick(view, 3, 11)
    _feed(view, "DRIVE_ENCODER", 3, position=10, speed_meas=99.5, counter=11)
    _feed(view, "DRIVE_CURRENT", 3, current=0.4, voltage_applied=1.1, counter=11, current_limited=0,
          voltage_saturated=0)
    _feed(view, "CTRL_DIAG", 3, bad_length=1, bad_value=2, stale_frames=0, refused=3)
    _feed(view, "DRIVE_DIAG", 3, bad_length=0, bad_value=1, unknown_kind=1, refused_inject=6)
    _feed(view, "DRIVE_DIAG2", 3, stale_cmd=7, refused_ctrl=0, duplicate_cmd=8)
    _feed(view, "CTRL_TIMING", 3, wake_p99=50, exec_p99=90, wake_max=200, missed_cycles=5)
    _feed(view, "CTRL_HEARTBEAT", 1, state=2, mode=0, overruns=0, missed_samples=0, reason=0, latched=0)
    st = view.status(3)
    assert (st.node, st.state, st.mode, st.reason, st.latched) == (3, "SAFE_STOP", "SENSOR", "drive_latched", True)
    assert (st.drive_state, st.drive_fault) == ("ESTOP", "abrupt")
    assert st.w_meas_rpm == pytest.approx(99.5, abs=0.01) and st.current_a == pytest.approx(0.4, abs=1e-4)
    assert st.w_ref_rpm == pytest.approx(100.0, abs=0.01) and st.voltage_v == pytest.approx(1.2, abs=1e-3)
    c = st.counters
    assert (c.overruns, c.missed_samples, c.missed_cycles, c.watchdog_trips) == (4, 9, 5, 2)
    assert (c.ctrl_bad_frames, c.ctrl_refused, c.drive_bad_frames, c.drive_refused_inject) == (3, 3, 2, 6)
    assert (c.drive_stale_cmd, c.drive_duplicate_cmd) == (7, 8)
    assert set(st.frames) == {"CTRL_HEARTBEAT", "DRIVE_HEARTBEAT", "CTRL_STATUS", "CTRL_SIGNALS", "DRIVE_ENCODER",
                              "DRIVE_CURRENT", "CTRL_DIAG", "DRIVE_DIAG", "DRIVE_DIAG2", "CTRL_TIMING"}
    assert view.axes() == [1, 3] and view.status(1).drive_state is None  # node 1: its controller only
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.state = "RUNNING"  # type: ignore[misc]  # frozen: a record, not a handle


def test_nodes_are_heard_by_their_heartbeats_and_forgotten_when_they_stop():
    view = BusView()
    _feed(view, "DRIVE_HEARTBEAT", 2, t=1.0, state=1, error_flags=0, watchdog_trips=0, fault_kind=0, uptime=3.0)
    _feed(view, "CTRL_HEARTBEAT", 2, t=1.0, state=2, mode=0, overruns=0, missed_samples=0, reason=0, latched=0)
    _feed(view, "DRIVE_HEARTBEAT", 5, t=1.3, state=0, error_flags=0, watchdog_trips=0, fault_kind=0, uptime=0.5)
    got = view.nodes(1.35)
    assert [(n.node, n.role, n.state, n.protocol) for n in got] == [
        (2, "controller", "RUNNING", PROTOCOL_VERSION), (2, "drive", "ENABLED", PROTOCOL_VERSION),
        (5, "drive", "DISABLED", PROTOCOL_VERSION)]
    assert got[1].uptime_s == pytest.approx(3.0) and got[0].uptime_s is None
    assert [n.node for n in view.nodes(1.0 + GONE_S + 0.01)] == [5]  # node 2 fell silent
    assert [n.node for n in view.nodes(1.35, role="controller")] == [2]
    # frames older than max_age are left out of a status
    assert view.axes(1.0 + GONE_S + 0.01, max_age=GONE_S) == [5]
    assert view.status(2, 1.0 + GONE_S + 0.01, max_age=GONE_S).drive_state is None


def test_the_client_is_not_woken_for_sync_commands_or_truth():
    view = BusView()
    _feed(view, "SYNC", counter=1)
    _feed(view, "VOLTAGE_CMD", 1, voltage=1.0, counter=1, enable=1)
    _feed(view, "DRIVE_TRUTH", 1, speed_true=1.0, counter=1, load_torque=0.0)
    assert view.frames == 0
    flt = compile_filters(can_filters(C))
    for name in C.by_name:
        for node in (1, 17, 31):
            aid = C.frame_id(name, node)
            assert matches(flt, aid, False) == (name in CONSUMED), (name, node)


def test_requests_are_checked_before_a_frame_is_built():
    cases = [
        (lambda: rq.inject_frames(C, "w", 1, "gain", 0.0, {"g": 99.0}), "gain.g: 99.0 is out of range"),
        (lambda: rq.inject_frames(C, "w", 1, "melt", 0.0, {}), "'melt' is not a fault kind"),
        (lambda: rq.inject_frames(C, "w", 1, "incipient", 0.0, {"slope": 1.0}), "u"),
        (lambda: rq.speed_frames(C, "w", 1, 9000.0, "step", {}), "speed_rpm: 9000.0 is out of range"),
        (lambda: rq.speed_frames(C, "w", 1, 100.0, "warp", {}), "profile: 'warp' is not allowed"),
        (lambda: rq.speed_frames(C, "w", 1, 100.0, "trapezoid", {"hold_s": 1.0}), "in order"),
        (lambda: rq.speed_frames(C, "w", 1, 100.0, "stop", {}), "takes no speed"),
        (lambda: rq.command_frame(C, "w", "clear", "motor", None), "target: 'motor' is not allowed"),
        (lambda: rq.node_arg("w", 40), "node 40 is not a node ID"),
    ]
    for make, needle in cases:
        with pytest.raises(BadParameter, match=needle):
            make()
    # addressed to the node asked for
    assert {f.arbitration_id for f in rq.speed_frames(C, "w", 3, 100.0, "ramp_hold", {"ramp_s": 1.0})} == {0x323}
    frames, fault = rq.inject_frames(C, "w", 2, "abrupt", 0.5, {"magnitude_rpm": 40.0})
    assert {f.arbitration_id for f in frames} == {0x302} and len(frames) == 2 and fault.start == 0.5
    assert rq.command_frame(C, "w", "estop", "all", None).arbitration_id == 0x0A0  # to every node
    assert rq.command_frame(C, "w", "clear", "ctrl", 4).arbitration_id == 0x0A4
    assert rq.call("inject", "abrupt", node=2) == "inject('abrupt', node=2)"
