"""ControllerNode in exact time (no bus, no sleeping): the supervision rules to the tick."""

from __future__ import annotations

import math

from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.node import (INIT, R_DRIVE_LATCHED, R_ESTOP, R_HB_LOST, R_MISSING, RUNNING, SAFE_STOP,
                                      WAIT_DRIVE)
from tests.node_harness import C, NodeHarness


def _running(h: NodeHarness) -> None:
    n = h.run_until(lambda node: node.state == RUNNING, 200)
    assert h.node.state == RUNNING, n


def test_running_after_start_ticks_good_samples_and_enabled_only_then():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    assert h.node.state == INIT
    cmds = [h.tick() for _ in range(cfg.loop.start_ticks)]
    assert h.node.state == WAIT_DRIVE and all(c["enable"] == 0 and c["voltage"] == 0.0 for c in cmds)
    cmd = h.tick()  # the 51st good sample
    assert h.node.state == RUNNING and cmd["enable"] == 1
    assert [tr[2:4] for tr in h.node.transitions] == [("INIT", "WAIT_DRIVE"), ("WAIT_DRIVE", "RUNNING")]
    assert abs(h.node.stats()["supervision"]["wait_drive_max_s"] - cfg.loop.start_ticks * cfg.core.period) < 1e-9


def test_missing_limit_consecutive_missing_samples_stop_the_motor_and_fewer_do_not():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(cfg.loop.missing_limit - 1):
        h.tick(speed=None)
    h.tick()  # one good sample resets the run
    assert h.node.state == RUNNING
    for n in range(cfg.loop.missing_limit):
        cmd = h.tick(speed=None)
        assert h.node.state == (SAFE_STOP if n == cfg.loop.missing_limit - 1 else RUNNING)
    assert h.node.reason == R_MISSING and cmd["enable"] == 0 and cmd["voltage"] == 0.0
    assert h.node.safe_stops == 1


def test_samples_of_another_tick_are_stale_not_samples():
    h = NodeHarness()
    _running(h)
    for _ in range(3):
        k = h.k
        h.tick(speed=None, extra=[("DRIVE_ENCODER", dict(position=0, speed_meas=100.0, counter=(k - 1) & 0xFFFF)),
                                  ("DRIVE_CURRENT", dict(current=0.1, voltage_applied=0.0, counter=(k - 1) & 0xFFFF,
                                                         current_limited=0, voltage_saturated=0))])
    assert h.node.counters.stale_frames == 6 and h.node.state == SAFE_STOP and h.node.reason == R_MISSING


def test_a_silent_drive_heartbeat_stops_after_the_timeout_to_the_tick():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(heartbeat=True)
    t_hb = h.t_ns - h.period_ns
    # samples keep coming, the heartbeat does not: SAFE_STOP at the first tick whose window
    # closes more than drive_heartbeat_timeout after it (the window closes 1 ms after SYNC)
    while h.node.state == RUNNING:
        h.tick(heartbeat=False)
    t_stop = h.t_ns - h.period_ns + 1_000_000
    assert h.node.reason == R_HB_LOST
    assert 0 < (t_stop - t_hb) / 1e9 - cfg.loop.drive_heartbeat_timeout <= cfg.core.period


def test_a_latched_drive_is_not_fought_and_its_watchdog_is_acknowledged_on_clear():
    h = NodeHarness()
    _running(h)
    h.drive_state = 2  # WATCHDOG
    cmd = h.tick(heartbeat=True)
    assert h.node.state == SAFE_STOP and h.node.reason == R_DRIVE_LATCHED and cmd["enable"] == 0
    h.feed("CTRL_COMMAND", command=1, target=1)  # CLEAR: the cause (the latch) is ours to acknowledge
    h.tick(heartbeat=True)
    assert h.node.state == RUNNING


def test_estop_latches_and_clear_restarts_once_the_samples_are_good():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=1))])  # ESTOP for CTRL
    assert h.node.state == SAFE_STOP and h.node.reason == R_ESTOP
    for _ in range(200):
        assert h.tick()["enable"] == 0  # auto_recover is off by default: stays stopped
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=0))])  # CLEAR (ALL)
    assert h.node.state == RUNNING
    assert [tr[3] for tr in h.node.transitions][-2:] == ["SAFE_STOP", "RUNNING"]


def test_a_forged_heartbeat_whose_uptime_does_not_follow_the_clock_is_ignored():
    h = NodeHarness()
    _running(h)
    h.tick(heartbeat=True)
    h.tick(extra=[("DRIVE_HEARTBEAT", dict(state=3, error_flags=0, watchdog_trips=0, fault_kind=0, uptime=999.0))])
    assert h.node.state == RUNNING and h.node.counters.implausible_heartbeats == 1


def test_the_command_delay_reaches_the_observer_and_status_follows_the_command():
    h = NodeHarness()
    _running(h)
    for _ in range(20):
        h.tick()
    assert abs(h.node.core.observer.delay - 0.0006) < 1e-12  # what the harness's shell measured
    status = [v for n, v in h.sent if n == "CTRL_STATUS"]
    cmds = [v for n, v in h.sent if n == "VOLTAGE_CMD"]
    assert status[-1]["counter"] == cmds[-1]["counter"] and status[-1]["mode"] == 0
    assert all(math.isfinite(c["voltage"]) for c in cmds)


def test_frames_are_the_dbc_s_with_values_clipped_to_its_ranges():
    """What the node sends decodes with the DBC; a residual beyond CTRL_STATUS's range is
    sent as the range's end (the DBC is the only place that limit is written)."""
    h = NodeHarness()
    _running(h)
    h.tick(speed=3000.0)  # a residual of ~2,900 rpm: detection, and a residual off the scale
    st = [v for n, v in h.sent if n == "CTRL_STATUS"][-1]
    assert st["residual"] == C.limits("CTRL_STATUS", "residual")[1] == 409.5
