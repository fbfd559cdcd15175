"""ControllerNode in exact time (no bus, no sleeping): the supervision rules to the tick."""

from __future__ import annotations

import math

import pytest

from hw.config import DriveConfig
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.supervision import (INIT, R_BUS_LOST, R_DRIVE_LATCHED, R_ESTOP, R_HB_LOST, R_IMPLAUSIBLE,
                                             R_MISSING, R_NONFINITE, REASONS, RUNNING, SAFE_STOP, WAIT_DRIVE)
from smofc_common.config import from_dict
from smofc_daemon.core.fdi import ESTIMATED, SENSOR as SENSOR_MODE
from tests.support.node_harness import C, NodeHarness, _NoTiming

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep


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
    assert abs(h.node.stats()["supervision"]["wait_drive_max_s"] - cfg.loop.start_ticks * cfg.core.period_s) < 1e-9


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


#: the README's bound on the true-speed error of the demo once the feedback is on the
#: estimate, rpm; a blackout the loop rides through must not cost more than that
RIDE_THROUGH_ERROR_RPM = 10.0


@pytest.mark.parametrize("at_s", [1.0, 3.0], ids=["in-the-ramp", "holding"])
def test_a_blackout_shorter_than_missing_limit_is_ridden_through_on_the_last_command(at_s):
    """The default rides through missing_limit - 1 ticks without samples (18 ms at 500 Hz:
    this VM stretches a busy tick to 6-13 ms several times a minute,
    scripts/bench/stretch.py): the last command is held, the loop stays RUNNING, nothing is
    detected, and the true speed stays within the README's 10 rpm of the reference. The
    physics: 18 ms at the held voltage moves this motor by at most the reference's ramp
    (50 rpm/s, 0.9 rpm) plus what the load and friction do meanwhile. The default limit is
    at least the drive's own watchdog (cmd_timeout_s 20 ms, 10 ticks): the controller does
    not give up before the drive would."""
    cfg = DaemonConfig()
    assert cfg.loop.missing_limit * cfg.core.period_s >= DriveConfig().drive.cmd_timeout_s - 1e-9
    h = NodeHarness(cfg)
    _running(h)
    k0, gap = h.k, cfg.loop.missing_limit - 1
    held, err = [], []
    while h.k - k0 < int((at_s + 1.0) / cfg.core.period_s):
        t = (h.k - k0) * cfg.core.period_s
        blind = at_s <= t < at_s + gap * cfg.core.period_s
        cmd = h.tick(speed=None if blind else "plant")
        if blind:
            held.append(cmd["voltage"])
        if h.node.out is not None and t >= at_s:
            err.append(abs(h.io.plant.state.w * 60 / (2 * math.pi) - h.node.out.w_ref))
    assert len(held) == gap and len(set(held)) == 1 and held[0] != 0.0, held  # the last command, held
    assert h.node.state == RUNNING and h.node.safe_stops == 0
    assert h.node.counters.detections == 0 and h.node.mode == SENSOR_MODE
    assert max(err) <= RIDE_THROUGH_ERROR_RPM, max(err)


def test_samples_of_another_tick_are_stale_not_samples():
    h = NodeHarness()
    _running(h)
    n = h.cfg.loop.missing_limit
    for _ in range(n):
        k = h.k
        h.tick(speed=None, extra=[("DRIVE_ENCODER", dict(position=0, speed_meas=100.0, counter=(k - 1) & 0xFFFF)),
                                  ("DRIVE_CURRENT", dict(current=0.1, voltage_applied=0.0, counter=(k - 1) & 0xFFFF,
                                                         current_limited=0, voltage_saturated=0))])
    assert h.node.counters.stale_frames == 2 * n and h.node.state == SAFE_STOP and h.node.reason == R_MISSING


def test_a_silent_drive_heartbeat_stops_after_the_timeout_to_the_tick():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(heartbeat=True)
    t_hb = h.t_ns - h.period_ns
    # samples keep coming, the heartbeat does not: SAFE_STOP at the first tick whose window
    # closes more than drive_heartbeat_timeout_s after it (the window closes 1 ms after SYNC)
    while h.node.state == RUNNING:
        h.tick(heartbeat=False)
    t_stop = h.t_ns - h.period_ns + 1_000_000
    assert h.node.reason == R_HB_LOST
    assert 0 < (t_stop - t_hb) / 1e9 - cfg.loop.drive_heartbeat_timeout_s <= cfg.core.period_s


def test_a_latched_drive_is_not_fought_and_its_watchdog_is_acknowledged_on_clear():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.drive_state = 2  # WATCHDOG
    cmd = h.tick(heartbeat=True)
    assert h.node.state == SAFE_STOP and h.node.reason == R_DRIVE_LATCHED and cmd["enable"] == 0
    h.drive_state = 0  # our enable = 0 commands acknowledged it: DISABLED
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=1))])  # CLEAR (CTRL)
    # as at start-up: RUNNING on the (start_ticks + 1)th good tick counted from the stop
    # (the tick of the CLEAR is the first of them), not from before it
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    assert h.node.state == RUNNING and 1 + n == cfg.loop.start_ticks + 1


def _last(h: NodeHarness, name: str) -> dict:
    return [v for n, v in h.sent if n == name][-1]


def test_an_estop_holds_under_auto_recover_until_a_clear_and_restarts_start_ticks_after_it(caplog):
    """A log once seen: with auto_recover an ESTOP lasted one tick. It holds now, and
    the restart takes start_ticks good samples counted from the CLEAR."""
    cfg = DaemonConfig()
    cfg.loop.auto_recover = True
    h = NodeHarness(cfg)
    _running(h)
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=1))])  # ESTOP (CTRL)
    for _ in range(1000):  # 2 s of good samples and a live drive
        assert h.tick()["enable"] == 0
    assert h.node.state == SAFE_STOP and h.node.reason == R_ESTOP and h.node.latched
    hb = _last(h, "CTRL_HEARTBEAT")
    assert hb["state"] == SAFE_STOP and hb["reason"] == R_ESTOP and hb["latched"] == 1
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=0))])  # CLEAR (ALL)
    # the cause is gone at the end of the CLEAR's tick: start_ticks + 1 good ticks after it
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    assert n == cfg.loop.start_ticks + 1 and not h.node.latched


def test_a_second_estop_after_the_clear_latches_again():
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=1))])
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=1))])  # accepted: RUNNING in start_ticks
    for _ in range(10):
        h.tick()
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=1))])  # again, before the restart
    for _ in range(500):
        h.tick()
    assert h.node.state == SAFE_STOP and h.node.latched


@pytest.mark.parametrize("reason", [R_NONFINITE, R_IMPLAUSIBLE])
def test_non_finite_output_and_implausible_samples_latch_whatever_auto_recover_says(reason):
    cfg = DaemonConfig()
    cfg.loop.auto_recover = True
    h = NodeHarness(cfg)
    _running(h)
    if reason == R_NONFINITE:
        h.node.core.observer.z = math.nan  # a corrupted state: the guard is what is tested
        h.tick()
    else:
        for _ in range(cfg.loop.missing_limit):
            h.tick(speed=9000.0)  # in the DBC's range, beyond max_speed_rpm
    assert h.node.state == SAFE_STOP and h.node.reason == reason
    for _ in range(500):
        h.tick()
    assert h.node.state == SAFE_STOP and h.node.latched


def test_a_transient_stop_recovers_by_itself_start_ticks_after_it_and_a_second_one_within_the_holdoff_latches(
        caplog):
    cfg = DaemonConfig()
    cfg.loop.auto_recover = True
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert h.node.state == SAFE_STOP and h.node.reason == R_MISSING and not h.node.latched
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    assert n == cfg.loop.start_ticks + 1  # the first good tick after the stop is tick 1 of them
    t_recovered = h.t_ns
    # a second stop 1 s later (< recover_holdoff_s): latched, said once
    for _ in range(500):
        h.tick()
    caplog.clear()
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert (h.t_ns - t_recovered) / 1e9 < cfg.loop.recover_holdoff_s
    for _ in range(2000):
        h.tick()
    assert h.node.state == SAFE_STOP and h.node.latched and _last(h, "CTRL_HEARTBEAT")["latched"] == 1
    said = [r for r in caplog.records if "automatic recovery" in r.getMessage()]
    assert len(said) == 1, [r.getMessage() for r in caplog.records]
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=0))])
    assert h.run_until(lambda node: node.state == RUNNING, 500) < 500
    # after an operator's restart a stop is transient again once the hold-off is over
    for _ in range(int(cfg.loop.recover_holdoff_s / cfg.core.period_s) + 10):
        h.tick()
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert h.node.state == SAFE_STOP and not h.node.latched
    assert h.run_until(lambda node: node.state == RUNNING, 500) < 500


@pytest.mark.parametrize("auto_recover", [True, False])
def test_a_lost_bus_stops_the_motor_on_the_tick_it_is_reported_and_is_a_transient_cause(auto_recover, caplog):
    """Bus-off or a link that is down (the shell's word) stops at once, before
    missing_limit ticks of missing samples could; it names the bus, not the samples. It
    is transient: auto_recover restarts start_ticks good ticks after the bus is back, and
    a CLEAR while it is still lost is refused."""
    cfg = DaemonConfig()
    cfg.loop.auto_recover = auto_recover
    h = NodeHarness(cfg)
    _running(h)
    cmd = h.tick(speed=None, bus_lost=True)
    assert h.node.state == SAFE_STOP and h.node.reason == R_BUS_LOST and h.node.latched == (not auto_recover)
    assert cmd["enable"] == 0 and cmd["voltage"] == 0.0
    # samples may even come while the controller reports bus-off: nothing restarts
    caplog.clear()
    for _ in range(3 * cfg.loop.start_ticks):
        h.tick(bus_lost=True, extra=[("CTRL_COMMAND", dict(command=1, target=0))])
    assert h.node.state == SAFE_STOP and h.node.reason == R_BUS_LOST
    assert any("clear refused" in r.getMessage() for r in caplog.records)
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    if auto_recover:
        assert n == cfg.loop.start_ticks + 1
    else:
        assert h.node.state == SAFE_STOP
        h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=0))])
        assert h.run_until(lambda node: node.state == RUNNING, 10) <= 1  # good ticks since the bus came back


def test_a_clear_landing_on_a_tick_that_missed_its_window_is_taken_while_the_samples_flow(caplog):
    """The CLEAR is judged as a running loop is: samples within missing_limit ticks and a
    live drive heartbeat, not on the one tick it lands on. In a loaded guest the CLEAR's
    tick missed its answers while they flowed: refused, and the operator's second CLEAR
    was held back by the log's throttle (tests/test_socketcan.py's bus-off test waited
    20 s for RUNNING). A CLEAR after missing_limit ticks without samples is still refused."""
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=1))])  # ESTOP (CTRL)
    for _ in range(20):
        h.tick()
    caplog.clear()
    h.tick(speed=None, extra=[("CTRL_COMMAND", dict(command=1, target=1))])  # CLEAR, its tick's answers late
    assert not any("clear refused" in r.getMessage() for r in caplog.records)
    assert not h.node.latched
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    assert h.node.state == RUNNING and n <= cfg.loop.start_ticks + 1, n
    # the samples gone for missing_limit ticks: the cause of a samples_missing stop is present
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert h.node.state == SAFE_STOP and h.node.reason == R_MISSING
    caplog.clear()
    h.tick(speed=None, extra=[("CTRL_COMMAND", dict(command=1, target=1))])
    assert any("clear refused" in r.getMessage() for r in caplog.records)


def test_a_clear_to_all_after_an_estop_to_all_is_not_undone_by_the_drives_last_heartbeat():
    """ESTOP to all latches the controller and the drive (state ESTOP in its heartbeat).
    The CLEAR to all releases both; the drive's heartbeat comes at 10 Hz, so for up to
    100 ms its last one still says ESTOP. That stale state must not re-latch the
    controller (it did: `smofc estop` then `smofc clear --target all` left it stopped,
    found on vcan0); a heartbeat that still says ESTOP after the CLEAR does."""
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=0))])
    h.drive_state = 3  # the drive latched its own ESTOP
    h.tick(heartbeat=True)
    assert h.node.state == SAFE_STOP
    h.tick(heartbeat=False, extra=[("CTRL_COMMAND", dict(command=1, target=0))])
    for _ in range(20):  # the drive's next heartbeat is up to 100 ms away
        h.tick(heartbeat=False)
    assert h.node.state == SAFE_STOP and not h.node.latched, (h.node.reason, h.node.latched)
    h.drive_state = 0  # its next heartbeat: released (DISABLED)
    h.tick(heartbeat=True)
    n = h.run_until(lambda node: node.state == RUNNING, 500)
    assert h.node.state == RUNNING and n <= cfg.loop.start_ticks + 1, n
    # a drive that is still latched after the CLEAR re-latches us, as before
    h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=0))])
    h.drive_state = 3
    h.tick(heartbeat=True)
    h.tick(heartbeat=False, extra=[("CTRL_COMMAND", dict(command=1, target=0))])
    h.tick(heartbeat=True)  # still ESTOP: the drive did not take the CLEAR
    assert h.node.state == SAFE_STOP and h.node.latched and h.node.reason == R_DRIVE_LATCHED


def test_a_clear_while_the_cause_persists_is_refused_and_not_kept(caplog):
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    while h.node.state == RUNNING:
        h.tick(heartbeat=False)  # the drive falls silent
    assert h.node.reason == R_HB_LOST
    caplog.clear()
    h.tick(heartbeat=False, extra=[("CTRL_COMMAND", dict(command=1, target=0))])  # one CLEAR, still silent
    assert any("clear refused" in r.getMessage() for r in caplog.records)
    for _ in range(500):  # the drive is back: the refused clear must not act now
        h.tick(heartbeat=True)
    assert h.node.state == SAFE_STOP
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=0))])
    assert h.node.state == SAFE_STOP or h.node.state == RUNNING
    assert h.run_until(lambda node: node.state == RUNNING, 10) <= 1  # cause gone long ago: at once


def test_a_latched_detection_returns_to_the_sensor_on_a_clear_once_the_residual_allows(caplog):
    """fdi.latch: a +60 rpm sensor offset is detected and the feedback stays on the
    estimate after the offset is gone (latched, 2 s: 4x the readmit time would have
    re-admitted it unlatched). A CLEAR while the offset is present is refused, logged and
    counted, and changes nothing; one after it is gone returns the feedback to the sensor
    on that very tick, the loop RUNNING throughout."""
    cfg = from_dict(DaemonConfig, {"core": {"fdi": {"latch": True}}})
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(2000):  # past the 3 s commissioning window (rls.commissioning_s), which inhibits detection
        h.tick()
    n = h.run_until(lambda node: node.mode == ESTIMATED, 50, offset_rpm=60.0)
    assert h.node.mode == ESTIMATED, n
    for _ in range(100):
        h.tick(offset_rpm=60.0)
    caplog.clear()
    h.tick(offset_rpm=60.0, extra=[("CTRL_COMMAND", dict(command=1, target=1))])
    assert h.node.mode == ESTIMATED and h.node.counters.refused_clears == 1
    assert any("clear refused: the speed sensor is still faulty" in r.getMessage() for r in caplog.records)
    for _ in range(1000):  # the sensor is good again; the detection holds (latched)
        h.tick()
    assert h.node.mode == ESTIMATED and h.node.state == RUNNING
    h.tick(extra=[("CTRL_COMMAND", dict(command=1, target=1))])
    assert h.node.mode == SENSOR_MODE and h.node.state == RUNNING and h.node.counters.refused_clears == 1
    assert h.node.core.fdi.events[-1].kind == "clear"
    for _ in range(500):
        h.tick()
    assert h.node.mode == SENSOR_MODE and h.node.state == RUNNING  # no detection from the return


def test_a_restarted_drive_is_taken_after_the_heartbeat_timeout_not_before():
    """E2E check of DRIVE_HEARTBEAT: an uptime that jumps back is a forgery while the drive
    is heard, and a restarted drive once it has been silent for longer than the timeout."""
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(500):  # 1 s of uptime: a restarted drive's 0.1 s is far behind it
        h.tick()
    h.tick(heartbeat=True)
    restarted = [("DRIVE_HEARTBEAT", dict(state=0, error_flags=0, watchdog_trips=0, fault_kind=0, uptime=0.1))]
    h.tick(heartbeat=False, extra=restarted)  # within the timeout: rejected
    assert h.node.counters.implausible_heartbeats == 1
    while h.node.state == RUNNING:
        h.tick(heartbeat=False)
    assert h.node.reason == R_HB_LOST
    h.tick(heartbeat=False, extra=restarted)  # after the silence: a new drive, taken
    assert h.node.counters.implausible_heartbeats == 1 and h.node.drive_state == 0


def test_the_restart_is_bumpless_no_speed_step_and_no_detection_from_it():
    """At 100 rpm, three samples lost, an automatic restart 0.1 s later while the motor
    coasted down: the observer starts at the measured speed and the reference rejoins
    from it, so the residual does not jump (a fresh observer at 0 rpm gives ~100 rpm of
    residual, a detection), and the speed does not dip (a reference restarted at 0 rpm
    would brake the motor)."""
    cfg = DaemonConfig()
    cfg.loop.auto_recover = True
    cfg.core.fdi.policy = "paper"  # follows single samples: any restart transient shows
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(int(4.0 / cfg.core.period_s)):  # the 2 s ramp and 2 s at 100 rpm
        h.tick()
    assert h.node.counters.detections == 0
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert h.node.state == SAFE_STOP
    stopped = []
    while h.node.state != RUNNING:
        h.tick()
        stopped.append(h.io.plant.state.w * 60 / (2 * math.pi))
    w_restart = stopped[-1]
    assert w_restart < 90.0  # 0 V brakes it (back-EMF into R): there is something to rejoin
    # what 0 V took off the speed over the armature's L/R (10 ms, 5 ticks): the dip the
    # restart may still see while the current builds up
    dip = stopped[-6] - stopped[-1]
    speeds = []
    for _ in range(int(2.0 / cfg.core.period_s)):
        h.tick()
        speeds.append(h.io.plant.state.w * 60 / (2 * math.pi))
    assert h.node.counters.detections == 0
    # no dip beyond that: rejoined from the speed it had, not restarted from 0 rpm
    assert min(speeds) > w_restart - dip, (w_restart, dip, min(speeds))
    assert abs(speeds[-1] - 100.0) < 2.0  # back on the profile


@pytest.mark.parametrize("reason", [r for r in REASONS if r != "none"])
def test_every_safe_stop_reason_of_the_dbc_is_reachable_and_reported(reason):
    from smofc.client.view import BusView
    from smofc.tools.tools_cli import format_status

    assert list(C.choices("CTRL_HEARTBEAT", "reason").values()) == list(REASONS)
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    _running(h)
    code = REASONS.index(reason)
    if reason == "drive_heartbeat_lost":
        while h.node.state == RUNNING:
            h.tick(heartbeat=False)
    elif reason == "samples_missing":
        for _ in range(cfg.loop.missing_limit):
            h.tick(speed=None)
    elif reason == "non_finite":
        h.node.core.observer.z = math.nan
        h.tick()
    elif reason == "estop":
        h.tick(extra=[("CTRL_COMMAND", dict(command=2, target=0))])
    elif reason == "drive_latched":
        h.drive_state = 3  # the drive's own ESTOP
        h.tick(heartbeat=True)
    elif reason == "implausible_samples":
        for _ in range(cfg.loop.missing_limit):
            h.tick(current=30.0)  # beyond max_current_a (the ADC's range)
    elif reason == "bus_lost":
        h.tick(speed=None, bus_lost=True)  # at once: not after missing_limit ticks
    elif reason == "axis_stopped":
        h._out([h.node.stop_for_peer(h.k - 1, h.t_ns)])  # the shell's stop_together, in the tick just run
    elif reason == "duplicate_node":
        # a second drive on node 1: its encoder answer to each SYNC comes besides ours
        from smofc_daemon.daemon.node import DUPLICATE_TICKS

        for _ in range(DUPLICATE_TICKS):
            h.tick(extra=[("DRIVE_ENCODER", dict(position=0, speed_meas=0.0, counter=h.k & 0xFFFF))])
    if reason == "shutdown":
        frames = h.node.shutdown_frames()
        h._out(frames)
    else:
        assert h.node.state == SAFE_STOP and h.node.reason == code
        h.tick(heartbeat=reason != "drive_heartbeat_lost")
        h.node._next_hb_ns = 0
        h._out(h.node.periodic(h.t_ns, _NoTiming()))
    hb = _last(h, "CTRL_HEARTBEAT")
    assert hb["state"] == SAFE_STOP and hb["reason"] == code and hb["latched"] == 1
    text = format_status({"CTRL_HEARTBEAT": hb})
    assert f"SAFE_STOP ({reason}" in text and "latched" in text
    # the client reads the frame itself the same way: the reason by its DBC name, latched
    view = BusView()
    view.feed(0.0, C.ids["CTRL_HEARTBEAT"], 0, C.pack("CTRL_HEARTBEAT", **hb), 0.0)
    st = view.status(1)
    assert (st.state, st.reason, st.latched) == ("SAFE_STOP", reason, True)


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


def test_a_detection_survives_a_safe_stop_and_its_automatic_recovery():
    """A disconnected sensor (reads 0 rpm) detected, then samples missing stop the loop
    and auto_recover restarts it while the sensor is still disconnected: the restart stays
    on the estimate from its first tick (the stop cleared nothing) and the motor is held
    near the reference, never driven by the reading of 0 rpm. Found by the soak, where
    the restart trusted the sensor again and re-detected it 52 samples later."""
    cfg = from_dict(DaemonConfig, {"loop": {"auto_recover": True, "recover_holdoff_s": 0.0}})
    h = NodeHarness(cfg)
    _running(h)
    for _ in range(2000):  # past the ramp and the commissioning window
        h.tick()
    h.run_until(lambda node: node.mode == ESTIMATED, 5, speed=0.0)
    assert h.node.mode == ESTIMATED
    for _ in range(cfg.loop.missing_limit):
        h.tick(speed=None)
    assert h.node.state == SAFE_STOP
    h.run_until(lambda node: node.state == RUNNING, 200, speed=0.0)
    assert h.node.state == RUNNING and h.node.mode == ESTIMATED  # on its first tick back
    for _ in range(500):  # 1 s on the disconnected sensor after the restart
        h.tick(speed=0.0)
        assert h.node.mode == ESTIMATED
    assert abs(h.io.plant.state.w * 60 / (2 * 3.141592653589793) - 100.0) < 10.0
