"""Supervision's one table (smofc_daemon/daemon/supervision.py RULES) is what runs: one
exact-time run reaches every rule, and every transition it records is one a rule allows."""

from __future__ import annotations

import math

import pytest

from smofc_common.config import from_dict
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.supervision import CAUSES, REASONS, RULES, STATE_NAMES, STOP, STOPPED, WIRE_STATE
from tests.support.node_harness import NodeHarness

pytestmark = pytest.mark.lockstep

CLEAR_ALL = ("CTRL_COMMAND", dict(command=1, target=0))
ESTOP_ALL = ("CTRL_COMMAND", dict(command=2, target=0))


def _ticks(h: NodeHarness, n: int, **kw) -> None:
    for _ in range(n):
        h.tick(**kw)


def _scenario() -> NodeHarness:
    """Every cause once, with auto_recover on (the transient ones recover, a second
    within the hold-off latches) and the operator's ones cleared."""
    h = NodeHarness(from_dict(DaemonConfig, {"loop": {"auto_recover": True, "recover_holdoff_s": 0.3}}))
    lp = h.cfg.loop
    _ticks(h, lp.start_ticks + 2)  # init, drive_ready
    _ticks(h, lp.missing_limit, speed=None)  # samples_missing
    _ticks(h, lp.start_ticks + 2)  # recovered
    _ticks(h, 3, bus_lost=True)  # bus_lost within the hold-off: latched
    _ticks(h, 10)
    h.tick(extra=[CLEAR_ALL])  # clear
    _ticks(h, lp.start_ticks + 2)  # cleared
    h.tick(extra=[ESTOP_ALL])  # estop
    h.drive_state = 3  # the drive's own ESTOP while we are stopped: drive_latched_itself
    _ticks(h, 60)  # its heartbeat carries it
    h.drive_state = 0
    h.tick(heartbeat=True, extra=[CLEAR_ALL])
    _ticks(h, lp.start_ticks + 60)
    h.drive_state = 2  # WATCHDOG: drive_latched (transient), long after the hold-off
    _ticks(h, 60)
    h.drive_state = 0
    _ticks(h, lp.start_ticks + 60)  # recovered
    for _ in range(300):  # heartbeat_lost: the drive goes silent, its samples flow
        h.tick(heartbeat=False)
        if h.node.state != WIRE_STATE["RUNNING"]:
            break
    _ticks(h, lp.start_ticks + 60)  # recovered
    h.node.core.observer.z = math.nan  # a corrupted state: non_finite
    h.tick()
    h.tick(extra=[CLEAR_ALL])
    _ticks(h, lp.start_ticks + 2)  # cleared
    # another axis stops by its own cause (the shell's stop_together): this one in the same tick
    h._out([h.node.stop_for_peer(h.k - 1, h.t_ns)])
    h.node.peer_stopped = True
    _ticks(h, lp.start_ticks + 2)
    assert h.node.state == WIRE_STATE["LATCHED"]  # not while the other axis is stopped
    h.node.peer_stopped = False
    _ticks(h, lp.start_ticks + 2)  # recovered
    assert h.node.state == WIRE_STATE["RUNNING"]
    # a second drive configured as our node: its answer to each SYNC besides ours
    for _ in range(3):
        h.tick(extra=[("DRIVE_ENCODER", dict(position=0, speed_meas=0.0, counter=h.k & 0xFFFF))])
    return h


def test_one_run_reaches_every_rule_of_the_table_and_records_only_transitions_it_allows():
    h = _scenario()
    sup = h.node.supervisor
    assert set(sup.fired) == {r.on for r in RULES}, {r.on for r in RULES} - set(sup.fired)
    allowed = set()
    for r in RULES:
        targets = ("RECOVERING", "LATCHED") if r.target == STOP else (r.target,)
        for src in r.sources:
            for dst in targets:
                allowed.add((STATE_NAMES[WIRE_STATE[src]], STATE_NAMES[WIRE_STATE[dst]], REASONS[r.reason]))
    seen = {tr[2:5] for tr in sup.transitions}
    assert seen <= allowed, seen - allowed
    assert {tr[4] for tr in sup.transitions} >= {REASONS[c] for c in CAUSES} - {"shutdown", "implausible_samples"}


def test_a_stop_latches_exactly_when_its_cause_says():
    """The cause table: an operator's cause latches whatever auto_recover says; a
    transient one latches without auto_recover; drive_latched unless the drive is in
    WATCHDOG (no heartbeat yet here: not WATCHDOG)."""
    for auto in (False, True):
        sup = NodeHarness(from_dict(DaemonConfig, {"loop": {"auto_recover": auto}})).node.supervisor
        for reason, cause in CAUSES.items():
            why = sup.latch_cause(reason)
            assert bool(why) == (cause.operator or not auto or bool(cause.unless)), (REASONS[reason], auto, why)
    assert set(STOPPED) == {s for s, w in WIRE_STATE.items() if STATE_NAMES[w] == "SAFE_STOP"}


def test_the_second_transient_stop_within_the_holdoff_latches_and_a_later_one_does_not():
    h = _scenario()
    tr = h.node.supervisor.transitions
    bus = next(i for i, t in enumerate(tr) if t[4] == "bus_lost")
    wd = next(i for i, t in enumerate(tr) if t[4] == "drive_latched" and t[2] == "RUNNING")
    assert tr[bus + 1][4] == "none" and tr[bus + 1][3] == "RUNNING"
    # bus_lost came 4 ms after the automatic recovery (hold-off 0.3 s): only the operator's CLEAR ended it
    assert h.node.supervisor.fired["clear"] >= 1
    assert tr[wd + 1][3] == "RUNNING"


def test_a_heartbeat_read_late_does_not_hold_off_the_live_ones_and_two_drives_never_take_turns():
    """A heartbeat taken from a queue (read 1 s after it was sent: the loop's start, a stall)
    anchors the uptime check 1 s off; the live ones that follow are refused once, then the
    second that follows the first is taken. Two drives on one ID interleave: the second's
    heartbeats are refused every time."""
    sup = NodeHarness().node.supervisor
    t0 = 10**12
    assert sup.drive_heartbeat(1, 10.0, t0)  # sent at uptime 10.0, read 1 s late
    assert not sup.drive_heartbeat(1, 11.1, t0 + 100_000_000)
    assert sup.drive_heartbeat(1, 11.2, t0 + 200_000_000) and sup.reanchored == 1
    assert sup.drive_heartbeat(1, 11.3, t0 + 300_000_000)
    sup = NodeHarness().node.supervisor
    for i in range(40):
        t = t0 + i * 100_000_000
        assert sup.drive_heartbeat(1, 5.0 + 0.1 * i, t)  # drive A, taken
        assert not sup.drive_heartbeat(3, 50.0 + 0.1 * i, t + 50_000_000)  # drive B, never
    assert sup.reanchored == 0 and sup.drive_state == 1
