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
