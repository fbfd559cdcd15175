"""The real-time stack as real processes on the local bus: drive + daemon, the test as a tool."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time

import pytest

from smofc_daemon.daemon.config import DaemonConfig
from tests.support.common import SMOFC, run_cli
from tests.support.stack import SAFE_STOP, start_daemon, start_drive, wait_running


#: This 2-vCPU VM stretches a busy tick to several milliseconds now and then
#: (scripts/bench/stretch.py), and the test process itself reads every frame. Tests that
#: are not about the limits give the stack a 100 ms drive watchdog; the daemon runs its
#: defaults (missing_limit 10 samples), and the limits themselves are tested with the
#: drive's default too (cmd_timeout_s 20 ms) in the kill tests below.


@pytest.fixture
def stack(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel)
    with node:
        wait_running(node, daemon)
        yield drive, daemon, node


def _by_counter(node, name):
    return {v["counter"]: (t, v) for t, v in node.seen[name]}


def test_the_loop_runs_answers_every_sync_and_tracks(stack, channel):
    drive, daemon, node = stack
    node.seen.clear()
    t0 = time.monotonic()
    node.pump(t0 + 6.0)
    syncs = [v["counter"] for _, v in node.seen["SYNC"]]
    cmds = {v["counter"] for _, v in node.seen["VOLTAGE_CMD"]}
    assert len(syncs) > 1000
    assert sum(1 for c in syncs if c in cmds) >= 0.999 * len(syncs)  # the issue: 99.9 %
    # counters only move forward (after an overrun they jump; never back, never twice)
    diffs = [(b - a) % 65536 for a, b in zip(syncs, syncs[1:])]
    assert all(1 <= d < 1000 for d in diffs)
    truth = [v["speed_true"] for t, v in node.seen["DRIVE_TRUTH"] if t > t0 + 3.0]
    assert truth and all(abs(w - 100.0) < 10.0 for w in truth)  # fault-free, on the sensor
    r = run_cli(["status", "--can-channel", channel])
    assert r.returncode == 0 and "controller: RUNNING" in r.stdout and "w_ref 100.00" in r.stdout, r.stdout
    r = run_cli(["status", "--can-channel", channel, "--json"])  # the same for a script: one object
    ax = json.loads(r.stdout)["axes"]
    assert r.returncode == 0 and [a["node"] for a in ax] == [1], ax  # a single-axis config is node 1
    st = ax[0]["frames"]
    assert ax[0]["state"] == "RUNNING" and ax[0]["mode"] == "SENSOR" and ax[0]["drive_state"] == "ENABLED"
    assert st["CTRL_HEARTBEAT"]["state"] == "RUNNING" and st["CTRL_HEARTBEAT"]["mode"] == "SENSOR"
    assert ax[0]["w_ref_rpm"] == pytest.approx(100.0) and st["DRIVE_HEARTBEAT"]["state"] == "ENABLED"


def test_abrupt_fault_switches_to_the_estimate_within_two_ticks(stack, channel, procs):
    drive, daemon, node = stack
    # past the ramp and the default's 3 s commissioning window (rls.commissioning_s: the
    # sensor is trusted in it), reading, so nothing stale queues up
    node.pump(time.monotonic() + 3.5)
    node.seen.clear()
    inj = subprocess.Popen(
        SMOFC + ["inject", "abrupt", "--can-channel", channel, "--no-confirm"], env=os.environ.copy()
    )
    procs.procs.append(inj)
    node.pump(time.monotonic() + 4.0)
    assert inj.wait(10) == 0
    syncs = [v["counter"] for _, v in node.seen["SYNC"]]
    pos = {c: n for n, c in enumerate(syncs)}  # tick order (counters jump after overruns)
    enc = [(v["counter"], v["speed_meas"]) for _, v in node.seen["DRIVE_ENCODER"] if v["counter"] in pos]
    first_bad = next(pos[c] for c, w in enc if w == 0.0)
    status = [(pos[v["counter"]], t, v["mode"]) for t, v in node.seen["CTRL_STATUS"] if v["counter"] in pos]
    switched = [(k, t) for k, t, m in status if m == 1 and k >= first_bad]
    assert switched and switched[0][0] - first_bad <= 2  # within 2 ticks (the issue)
    t_switch = switched[0][1]
    truth = [v["speed_true"] for t, v in node.seen["DRIVE_TRUTH"] if t > t_switch]
    modes = [v["mode"] for _, v in node.seen["CTRL_STATUS"]]
    # The 5 % of the reference, from the switch on: the lockstep simulator's dip is
    # 2.4 % (tests/test_sim.py); over the bus the samples lie on the SYNC grid too (the
    # drive latches them there), so the same bound holds.
    assert len(truth) > 500 and all(abs(w - 100.0) < 5.0 for w in truth), (min(truth), max(truth), sorted(set(modes)))
    assert 2 not in modes  # never fell back to SAFE_STOP


def test_incipient_fault_is_detected_and_tracking_continues(stack, channel):
    drive, daemon, node = stack
    node.pump(time.monotonic() + 2.5)
    r = run_cli(["inject", "incipient", "--slope", "1.0", "--u", "5", "--can-channel", channel])
    assert r.returncode == 0, r.stderr
    st = node.wait_for("CTRL_STATUS", 10.0, pred=lambda v: v["mode"] == 1)
    assert st is not None
    # Before detection the loop tracks the faulty reading, so the true speed sags by up
    # to the threshold (8 rpm); once on the estimate it comes back within 5 %.
    node.pump(time.monotonic() + 1.0)
    node.seen.clear()
    node.pump(time.monotonic() + 2.0)
    truth = [v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]]
    modes = {v["mode"] for _, v in node.seen["CTRL_STATUS"]}
    assert truth and all(abs(w - 100.0) < 15.0 for w in truth), (min(truth), max(truth), modes)  # as above
    assert 1 in modes and 2 not in modes


@pytest.fixture
def strict_stack(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.02}})
    daemon = start_daemon(procs, tmp_path, channel)
    with node:
        wait_running(node, daemon)
        yield drive, daemon, node


def test_drive_killed_gives_safe_stop_after_missing_limit_periods(strict_stack):
    drive, daemon, node = strict_stack
    node.seen.clear()
    node.pump(time.monotonic() + 0.3)
    os.kill(drive.pid, signal.SIGKILL)
    drive.wait()
    node.pump(time.monotonic() + 0.5)
    syncs = [v["counter"] for _, v in node.seen["SYNC"]]
    pos = {c: n for n, c in enumerate(syncs)}
    answered = [v["counter"] for _, v in node.seen["DRIVE_ENCODER"] if v["counter"] in pos]
    k_last = max(pos[c] for c in answered)
    stops = [
        v["counter"]
        for _, v in node.seen["CTRL_STATUS"]
        if v["mode"] == 2 and v["counter"] in pos and pos[v["counter"]] > k_last
    ]
    assert stops, "no SAFE_STOP after the drive died"
    k_stop = pos[stops[0]]
    # SYNC ticks from the last answer to SAFE_STOP: the default limit, not more
    assert 0 < k_stop - k_last <= DaemonConfig().loop.missing_limit
    hb = node.wait_for("CTRL_HEARTBEAT", 1.0)
    assert hb["state"] == SAFE_STOP and hb["reason"] == 2  # samples_missing
    cmds = [v for _, v in node.seen["VOLTAGE_CMD"] if pos.get(v["counter"], -1) > k_stop]
    assert cmds and all(v["voltage"] == 0.0 and v["enable"] == 0 for v in cmds)


def test_daemon_killed_leaves_the_drive_at_0_v(strict_stack):
    drive, daemon, node = strict_stack
    os.kill(daemon.pid, signal.SIGKILL)
    daemon.wait()
    time.sleep(0.03)  # > cmd_timeout_s (20 ms)
    s = node.run_sync(0.02, send_cmd=lambda k: False, counter0=40000)
    volts = [x.frames["DRIVE_CURRENT"]["voltage_applied"] for x in s if "DRIVE_CURRENT" in x.frames]
    assert volts and all(v == 0.0 for v in volts)
    hb = node.wait_for("DRIVE_HEARTBEAT", 1.0)
    assert hb["state"] == 2 and hb["watchdog_trips"] >= 1  # WATCHDOG, latched


def test_sigterm_ends_with_0_v_enable_off_and_exit_0(stack, procs):
    drive, daemon, node = stack
    node.seen.clear()
    node.pump(time.monotonic() + 0.2)
    t = time.monotonic()
    os.kill(daemon.pid, signal.SIGTERM)
    rc = daemon.wait(5)
    took = time.monotonic() - t
    node.pump(time.monotonic() + 0.2)
    last = node.seen["VOLTAGE_CMD"][-1][1]
    assert rc == 0 and last["voltage"] == 0.0 and last["enable"] == 0
    assert took < 1.0  # the 200 ms is a timing figure: see docs/performance.md; here only "not hung"


def test_clear_is_refused_while_the_drive_is_gone_and_one_clear_brings_the_loop_back(bus_env, channel, procs,
                                                                                      tmp_path):
    drive, node = start_drive(procs, tmp_path, channel)
    daemon = start_daemon(procs, tmp_path, channel)
    with node:
        wait_running(node, daemon)
        os.kill(drive.pid, signal.SIGKILL)
        drive.wait()
        assert node.wait_for("CTRL_HEARTBEAT", 2.0, pred=lambda v: v["state"] == SAFE_STOP) is not None
        # one clear while the cause is present: refused, and not kept for later
        assert run_cli(["clear", "--can-channel", channel]).returncode == 0
        drive2 = procs.start(SMOFC + ["drive", "--config", str(tmp_path / "drive.yaml")], name="drive2")
        # the drive is back on the bus (its start is seconds on a busy machine: a clear sent
        # before its first heartbeat is refused, rightly, and the test would hang on it)
        assert node.wait_for("DRIVE_HEARTBEAT", 15.0) is not None, open(drive2.log_path).read()[-2000:]
        # longer than the loop's sample window (10 ticks here): a kept clear would have acted
        time.sleep(0.5)
        hb = node.wait_for("CTRL_HEARTBEAT", 1.0)
        assert hb["state"] == SAFE_STOP and hb["latched"] == 1  # the refused clear did not act later
        assert "clear refused" in open(daemon.log_path).read()
        # the cause is gone: one clear
        assert run_cli(["clear", "--can-channel", channel]).returncode == 0
        wait_running(node, daemon, timeout=2.0)
        assert daemon.poll() is None and drive2.poll() is None


def test_notify_protocol_on_a_test_socket(bus_env, channel, procs, tmp_path):
    """READY=1 after the first good cycles, STATUS=, and WATCHDOG=1 every WatchdogSec/2
    (WATCHDOG_USEC 200 ms: 20 in 2 s). Counted over 2 s after READY: at least 15 (a
    stall of this VM may swallow a few; a daemon pinging every WatchdogSec sends 10)."""
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(15.0)
    drive, node = start_drive(procs, tmp_path, channel)
    start_daemon(procs, tmp_path, channel, env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    got = []
    t_ready = None
    try:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            got.append((time.monotonic(), sock.recv(4096).decode()))
            if t_ready is None and "READY=1" in got[-1][1]:
                t_ready = got[-1][0]
                deadline = t_ready + 2.0
                sock.settimeout(0.5)
    except TimeoutError:
        pass
    finally:
        sock.close()
        node.close()
    text = "\n".join(g for _, g in got)
    assert t_ready is not None and "STATUS=RUNNING" in text, text[-2000:]
    pings = [t for t, g in got if "WATCHDOG=1" in g and t_ready < t <= t_ready + 2.0]
    assert len(pings) >= 15, len(pings)
    ready_at = next(i for i, (_, g) in enumerate(got) if "READY=1" in g)
    assert any("WAIT_DRIVE" in g for _, g in got[:ready_at])


def test_bad_daemon_config_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("core:\n  fdi:\n    policy: lazy\n")
    r = run_cli(["run", "--config", str(bad)])
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "core.fdi.policy: 'lazy' is out of range (allowed: one of paper, robust)" in r.stderr
    bad.write_text("core:\n  observer:\n    k2: 5\n")
    r = run_cli(["run", "--config", str(bad)])
    assert r.returncode == 2 and "core.observer.k2: 5 is too small" in r.stderr
    r = run_cli(["ref", "step", "--speed-rpm", "9000"])
    assert r.returncode == 2 and "speed_rpm: 9000.0 is out of range" in r.stderr


def test_shipped_default_config_is_the_builtin_default():
    from smofc_common.config import load
    from smofc_daemon.daemon.config import DaemonConfig

    assert load(DaemonConfig, "configs/default.yaml") == load(DaemonConfig, None)


def test_low_latency_profile_configs_load_and_differ_where_they_say():
    from hw.config import DriveConfig
    from smofc_common.config import load
    from smofc_daemon.daemon.config import DaemonConfig

    d = load(DaemonConfig, "configs/lowlatency.yaml")
    assert (d.loop.wake_early_s, d.loop.spin_wait, d.realtime.cpus) == (0.0003, True, [1])
    dr = load(DriveConfig, "configs/drive-lowlatency.yaml")
    assert (dr.realtime.cpus, dr.drive.spin_us) == ([0], 300.0)
    assert set(d.realtime.cpus).isdisjoint(dr.realtime.cpus)  # pinned apart: both poll


def test_speed_ref_changes_the_running_reference(stack, channel):
    drive, daemon, node = stack
    r = run_cli(["ref", "step", "--speed-rpm", "150", "--can-channel", channel])
    assert r.returncode == 0, r.stderr
    sig = node.wait_for("CTRL_SIGNALS", 2.0, pred=lambda v: abs(v["w_ref"] - 150.0) < 0.01)
    assert sig is not None
    node.pump(time.monotonic() + 1.5)
    node.seen.clear()
    node.pump(time.monotonic() + 0.5)
    truth = [v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]]
    assert truth and abs(sum(truth) / len(truth) - 150.0) < 3.0


def test_speed_ref_is_refused_when_not_accepted(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel, {"security": {"accept_remote_reference": False}})
    with node:
        wait_running(node, daemon)
        # the tool reads the controller's CTRL_DIAG: the refusal is its exit, not only a log line
        r = run_cli(["ref", "step", "--speed-rpm", "150", "--can-channel", channel])
        assert r.returncode == 1 and "refused by the controller" in r.stderr, r.stderr
        node.pump(time.monotonic() + 1.0)
        refs = {round(v["w_ref"]) for _, v in node.seen["CTRL_SIGNALS"][-100:]}
        assert 150 not in refs
    assert "SPEED_REF refused" in open(daemon.log_path).read()


@pytest.mark.parametrize("period", [0.001, 0.0005])
def test_the_period_is_configuration_1_and_2_khz(bus_env, channel, procs, tmp_path, period):
    """The same daemon at 1 kHz and 2 kHz. The SYNC counter follows the
    absolute deadlines (it jumps over missed cycles), so counters per second of bus time
    equal 1/period however busy the machine is; every SYNC gets its VOLTAGE_CMD. How
    often the drive's answers make the shorter window is timing (scripts/bench/
    loop_timing.py), so supervision by missing samples is relaxed here; the control
    quality at these rates is checked in lockstep (tests/test_sim.py)."""
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel, {
        "core": {"period_s": period},
        "loop": {"collect_window_s": 0.6 * period, "missing_limit": 1000, "start_ticks": 5}})
    with node:
        wait_running(node, daemon)
        syncs, cmds, truth = [], set(), []
        sync_id, cmd_id, truth_id = (node.codec.ids[n] for n in ("SYNC", "VOLTAGE_CMD", "DRIVE_TRUTH"))
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            msg = node.bus.recv(timeout=0.1)
            if msg is None:
                continue
            d = node.codec.decode(msg)
            if d is None:
                continue
            if msg.arbitration_id == sync_id:
                syncs.append((msg.timestamp, d[1]["counter"]))
            elif msg.arbitration_id == cmd_id:
                cmds.add(d[1]["counter"])
            elif msg.arbitration_id == truth_id:
                truth.append((msg.timestamp, d[1]["speed_true"]))
    (t_a, c_a), (t_b, c_b) = syncs[0], syncs[-1]
    laps = sum(1 for (_, a), (_, b) in zip(syncs, syncs[1:]) if b < a)  # 16-bit counter wrapped
    rate = (c_b - c_a + 65536 * laps) / (t_b - t_a)
    assert abs(rate * period - 1.0) < 0.01, rate  # 1 % (SYNC stamps: one send jitter over 4 s)
    assert sum(1 for _, c in syncs if c in cmds) >= 0.99 * len(syncs)
    # and the plant is driven: past the ramp the true speed is near the reference
    late = [w for t, w in truth if t > truth[-1][0] - 1.0]
    assert late and abs(sum(late) / len(late) - 100.0) < 10.0, (min(late), max(late))
