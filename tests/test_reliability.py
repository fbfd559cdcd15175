"""Reliability and security: random frames into both receive paths (in process, with
hypothesis, and live into the running stack), lost and restarted nodes, implausible
values, floods, gated commands."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from hypothesis import given, settings, strategies as st

from hw.config import DriveConfig
from hw.drive import CONSUMED as DRIVE_CONSUMED, DriveNode
from smofc_protocol.protocol import Codec
from smofc_daemon.core.config import CoreConfig
from smofc_daemon.core.core import RPM_PER_RAD_S, ControlCore
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.node import CONSUMED as DAEMON_CONSUMED, ControllerNode
from smofc_daemon.daemon.supervision import R_IMPLAUSIBLE, R_MISSING
from tests.support.common import ROOT, SMOFC, assert_one_line_error, run_cli, write_config
from tests.support.stack import start_drive
from tests.support.node_harness import NodeHarness
from tests.support.stack import RUNNING, SAFE_STOP, start_daemon, wait_running

C = Codec()
ALL_IDS = sorted(C.ids.values()) + [0x7FF, 0x000]
frames = st.builds(lambda arb, data: can.Message(arbitration_id=arb, data=data, is_extended_id=False),
                   st.sampled_from(ALL_IDS), st.binary(min_size=0, max_size=8))


# ------------------------------------------------------ in process, hypothesis
@settings(max_examples=300, deadline=None)
@given(st.lists(frames, min_size=1, max_size=40))
def test_drive_receive_path_never_raises_and_counts_every_frame(msgs):
    node = DriveNode(DriveConfig())
    t = 0.0
    consumed = {C.ids[n] for n in DRIVE_CONSUMED}
    for m in msgs:
        t += 0.001
        out = node.handle(m, t)  # never raises
        for f in out:
            assert C.decode(f) is not None  # what it sends back is valid
        assert math.isfinite(node.v_out) and abs(node.v_out) <= 100.0
    n_consumed = sum(1 for m in msgs if m.arbitration_id in consumed)
    counted = sum(node.codec.decoded.values()) + sum(v for k, v in node.codec.errors.items() if k != "unknown_id")
    assert counted == n_consumed  # each frame on a consumed ID: decoded or an error, once


@settings(max_examples=300, deadline=None)
@given(st.lists(frames, min_size=1, max_size=40))
def test_daemon_receive_path_never_raises_and_counts_every_frame(msgs):
    node = ControllerNode(DaemonConfig())
    node.begin(7)
    consumed = {C.ids[n] for n in DAEMON_CONSUMED}
    for n, m in enumerate(msgs):
        node.on_frame(m.arbitration_id, bytes(m.data), 0, 10**9 + n * 10**6)  # never raises
    n_consumed = sum(1 for m in msgs if m.arbitration_id in consumed)
    counted = sum(node.codec.decoded.values()) + sum(v for k, v in node.codec.errors.items() if k != "unknown_id")
    assert counted == n_consumed


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.floats(-6000, 6000), st.floats(-10, 10)), min_size=5, max_size=60))
def test_any_plausible_sample_sequence_gives_a_finite_bounded_command(samples):
    """Whatever the (plausible: loop.max_*) samples, the core's command is finite and
    within the amplifier's range; the loop refuses the rest before the core sees them."""
    cfg = CoreConfig()
    core = ControlCore(cfg)
    for k, (w_rpm, i) in enumerate(samples):
        out = core.step(k * cfg.period_s, w_rpm / RPM_PER_RAD_S, i)
        assert out.finite and math.isfinite(out.V)
        assert abs(out.V) <= cfg.model.max_voltage_v + 1e-9
        core.update()


# ------------------------------------------------------------- the live stack
GATES_CLOSED_DRIVE = {"drive": {"cmd_timeout_s": 0.1, "allow_fault_injection": False, "accept_remote_commands": False}}
GATES_CLOSED_DAEMON = {"loop": {"missing_limit": 10, "auto_recover": True},
                       "security": {"accept_remote_reference": False, "accept_remote_commands": False}}


def start_stack(procs, tmp_path, channel, drive_extra, daemon_extra):
    cfg_d = {"can": {"interface": "localbus", "channel": channel}, "drive": {"cmd_timeout_s": 0.5}}
    for k, v in drive_extra.items():
        cfg_d[k] = {**cfg_d.get(k, {}), **v}
    path = write_config(tmp_path, "drive.yaml", cfg_d)
    stats = tmp_path / "drive-stats.json"
    from tests.support.bus_node import BusNode

    node = BusNode(channel)
    drive = procs.start(SMOFC + ["drive", "--config", str(path), "--stats-json", str(stats)], name="drive")
    assert node.wait_for("DRIVE_HEARTBEAT", 15.0) is not None
    cfg = {"can": {"interface": "localbus", "channel": channel}, **daemon_extra}
    dpath = write_config(tmp_path, "daemon.yaml", cfg)
    tj = tmp_path / "daemon.json"
    daemon = procs.start(SMOFC + ["run", "--config", str(dpath), "--stats-json", str(tj)], name="daemon")
    wait_running(node, daemon)
    return node, drive, daemon, stats, tj


def real_truth(seen) -> list[float]:
    """True speeds of the real drive: DRIVE_TRUTH frames heard within 3 ms after the SYNC
    of their counter, where that SYNC continues the daemon's rising counter chain (a
    fuzzed SYNC or DRIVE_TRUTH carries a random counter at a random time), one per SYNC."""
    chain, last, t_last = {}, None, -1.0
    for t, v in seen["SYNC"]:
        c = v["counter"]
        # a chain that a fuzzed SYNC started dies out: restart after 50 ms without a link
        if last is None or 0 < c - last <= 50 or t - t_last > 0.05:
            chain[c], last, t_last = t, c, t
    linked: dict[int, list[float]] = {}
    for t, v in seen["DRIVE_TRUTH"]:
        ts = chain.get(v["counter"])
        if ts is not None and 0 <= t - ts < 0.003:
            linked.setdefault(v["counter"], []).append(v["speed_true"])
    # a fuzzed DRIVE_TRUTH whose random counter and time happen to fit the chain (about one
    # in 30,000; seen once at 77,104 rpm) sits beside the real one of that SYNC: a counter
    # heard twice is ambiguous and left out
    return [vs[0] for vs in linked.values() if len(vs) == 1]


def test_real_truth_keeps_the_drives_frames_and_drops_an_impostor():
    """The filter of the fuzz test below: a fuzzed DRIVE_TRUTH with a fitting counter and
    time (seen once: 77,104 rpm in a run at 100 rpm) must not count as the motor's speed."""
    seen = {"SYNC": [(0.002 * k, {"counter": 10 + k}) for k in range(5)],
            "DRIVE_TRUTH": [(0.002 * k + 0.0005, {"counter": 10 + k, "speed_true": 100.0 + k}) for k in range(5)]}
    seen["DRIVE_TRUTH"].append((0.0045, {"counter": 12, "speed_true": 77103.9}))  # the impostor, beside SYNC 12's
    seen["DRIVE_TRUTH"].append((0.0030, {"counter": 999, "speed_true": 5.0}))  # off the chain
    assert sorted(real_truth(seen)) == [100.0, 101.0, 103.0, 104.0]


def test_live_fuzz_of_every_id_loses_nothing_and_obeys_nothing(bus_env, channel, procs, tmp_path):
    """>= 100,000 random frames on every ID into a running drive + daemon with
    every remote command gated off: both stay up and end RUNNING (a stop only for samples
    missing, this VM's stall, which auto_recover takes up), the motor follows the
    reference, no fault is activated, and each receiver's counters equal what its own
    decoder says of the frames sent, frame for frame."""
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, GATES_CLOSED_DRIVE, GATES_CLOSED_DAEMON)
    report = tmp_path / "fuzz.json"
    with node:
        node.pump(time.monotonic() + 2.5)  # past the ramp: the reference is 100 rpm from here
        fz = procs.start([sys.executable, str(ROOT / "scripts" / "fuzz_bus.py"), "--channel", channel,
                          "--frames", "100000", "--rate", "10000", "--ids", "all", "--report", str(report)],
                         name="fuzz")
        t_end = time.monotonic() + 60.0
        truth = []
        while fz.poll() is None and time.monotonic() < t_end:
            node.seen.clear()
            node.pump(time.monotonic() + 0.5)
            truth += real_truth(node.seen)
        assert fz.wait(30) == 0
        # The fuzzer also sends frames on the IDs the stack sends (heartbeats, DRIVE_TRUTH):
        # what the test hears during the run is polluted. States come from the logs, the
        # speed from DRIVE_TRUTH frames that follow the real SYNC chain (real_truth);
        # afterwards the bus is clean again.
        node.seen.clear()
        node.pump(time.monotonic() + 1.0)
        states = {v["state"] for _, v in node.seen["CTRL_HEARTBEAT"]}
        faults = {v["fault_kind"] for _, v in node.seen["DRIVE_HEARTBEAT"]}
    assert drive.poll() is None and daemon.poll() is None  # both up
    assert states == {RUNNING} and faults == {0}, (states, faults)  # no fuzzed FAULT_INJECT obeyed
    dlog, rlog = Path(drive.log_path).read_text(), Path(daemon.log_path).read_text()
    # nothing fuzzed was obeyed: no stop but for samples missing (a stall of this VM beside
    # a 10,000 frames/s sender, taken up again by auto_recover), no ESTOP, no fault
    stops = set(re.findall(r"SAFE_STOP: (\w+)", rlog))
    assert stops <= {"samples_missing"} and "ESTOP" not in dlog and "scheduled at" not in dlog, rlog[-2000:]
    assert len(truth) > 2000
    assert abs(sum(truth) / len(truth) - 100.0) < 5.0, (min(truth), max(truth))  # follows the reference
    assert procs.stop(daemon) == 0 and procs.stop(drive) == 0
    fr = json.loads(report.read_text())
    assert fr["frames"] == 100000 and fr["bus"]["tx_dropped"] == 0  # every frame delivered
    d, r = json.loads(stats.read_text()), json.loads(tj.read_text())
    exp_d, exp_r = fr["expected"]["drive"], fr["expected"]["daemon"]
    assert {k: v for k, v in d["codec_errors"].items() if k != "unknown_id" and v} == \
        {k: v for k, v in exp_d["codec_errors"].items() if v}
    assert {k: v for k, v in r["codec_errors"].items() if k != "unknown_id" and v} == \
        {k: v for k, v in exp_r["codec_errors"].items() if v}
    # frames only the fuzzer sends: decoded counts equal exactly
    for name in ("CTRL_COMMAND", "FAULT_INJECT"):
        assert d["decoded"].get(name, 0) == exp_d["decoded"].get(name, 0), name
    for name in ("CTRL_COMMAND", "SPEED_REF"):
        assert r["decoded"].get(name, 0) == exp_r["decoded"].get(name, 0), name
    # frames both send: the daemon's own plus the fuzzer's
    assert d["decoded"]["SYNC"] == r["counters"]["syncs"] + exp_d["decoded"].get("SYNC", 0)
    # every decoded CTRL_COMMAND addressed to a node was refused and counted there
    tg = {int(k): v for k, v in fr["ctrl_command_targets"].items()}
    assert d["counters"]["refused_ctrl"] == tg.get(0, 0) + tg.get(2, 0)
    assert r["counters"]["refused_commands"] >= tg.get(0, 0) + tg.get(1, 0)  # plus completed SPEED_REFs
    assert d["counters"]["stale_cmd"] > 0  # fuzzed VOLTAGE_CMDs were not applied


def test_well_formed_gated_commands_in_a_flood_are_all_refused(bus_env, channel, procs, tmp_path):
    """Structure-aware fuzzing of the gated IDs: every frame well formed (right length,
    values in range), 2,000/s. Random bytes almost never make a valid CTRL_COMMAND (6 in
    65,536); these all do. None is obeyed, each one addressed to a node is counted."""
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, GATES_CLOSED_DRIVE, GATES_CLOSED_DAEMON)
    node.close()
    report = tmp_path / "fuzz.json"
    fz = procs.start([sys.executable, str(ROOT / "scripts" / "fuzz_bus.py"), "--channel", channel, "--frames", "6000",
                      "--rate", "2000", "--ids", "CTRL_COMMAND,FAULT_INJECT,SPEED_REF", "--valid-fraction", "1",
                      "--report", str(report)], name="fuzz")
    assert fz.wait(60) == 0
    time.sleep(0.3)
    assert drive.poll() is None and daemon.poll() is None
    assert procs.stop(daemon) == 0 and procs.stop(drive) == 0
    fr, d, r = json.loads(report.read_text()), json.loads(stats.read_text()), json.loads(tj.read_text())
    tg = {int(k): v for k, v in fr["ctrl_command_targets"].items()}
    assert tg.get(0, 0) > 100 and tg.get(1, 0) > 100 and tg.get(2, 0) > 100
    assert d["counters"]["refused_ctrl"] == tg[0] + tg[2]
    assert r["counters"]["refused_commands"] >= tg[0] + tg[1]
    rlog, dlog = Path(daemon.log_path).read_text(), Path(drive.log_path).read_text()
    assert "SAFE_STOP: estop" not in rlog and "ESTOP: 0 V" not in dlog and "scheduled at" not in dlog


def test_restarted_drive_comes_back_by_itself_with_auto_recover(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel, {"loop": {"missing_limit": 10, "auto_recover": True}})
    with node:
        wait_running(node, daemon)
        os.kill(drive.pid, signal.SIGKILL)
        drive.wait()
        assert node.wait_for("CTRL_HEARTBEAT", 2.0, pred=lambda v: v["state"] == SAFE_STOP) is not None
        procs.start(SMOFC + ["drive", "--config", str(tmp_path / "drive.yaml")], name="drive2")
        assert node.wait_for("CTRL_HEARTBEAT", 15.0, pred=lambda v: v["state"] == RUNNING) is not None
    assert daemon.poll() is None  # the same daemon process throughout


def test_restarted_daemon_finds_the_drive_latched_at_0_v_and_enables_it(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.02}})
    daemon = start_daemon(procs, tmp_path, channel)
    with node:
        wait_running(node, daemon)
        os.kill(daemon.pid, signal.SIGKILL)
        daemon.wait()
        hb = node.wait_for("DRIVE_HEARTBEAT", 2.0, pred=lambda v: v["state"] == 2)  # WATCHDOG, latched
        assert hb is not None
        node.seen.clear()
        node.pump(time.monotonic() + 0.5)  # nobody commands it: it stays latched at 0 V
        assert {v["state"] for _, v in node.seen["DRIVE_HEARTBEAT"]} == {2}
        daemon2 = start_daemon(procs, tmp_path, channel, name="daemon2")
        wait_running(node, daemon2)  # its enable = 0 commands acknowledge the latch, then it enables
        assert node.wait_for("DRIVE_HEARTBEAT", 2.0, pred=lambda v: v["state"] == 1) is not None  # ENABLED
        node.seen.clear()
        node.pump(time.monotonic() + 2.0)
        truth = [v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]]
        assert truth and max(truth) > 50.0  # driven again


def test_a_peer_that_dies_and_returns_disturbs_nobody(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel)
    code = "import can, time; b = can.Bus(interface='localbus', channel=%r); time.sleep(60)" % channel
    with node:
        wait_running(node, daemon)
        for _ in range(3):
            p = subprocess.Popen([sys.executable, "-c", code], env=os.environ.copy())
            procs.procs.append(p)
            time.sleep(0.5)
            os.kill(p.pid, signal.SIGKILL)  # dies without closing its sockets
            p.wait()
        node.seen.clear()
        node.pump(time.monotonic() + 1.0)
        assert {v["state"] for _, v in node.seen["CTRL_HEARTBEAT"]} == {RUNNING}
    hb = [v for _, v in node.seen["CTRL_HEARTBEAT"]]
    assert hb and hb[-1]["reason"] == 0


def test_implausible_speed_is_refused_and_ends_in_safe_stop_with_its_reason(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel)
    with node:
        wait_running(node, daemon)
        r = run_cli(["inject", "abrupt", "--magnitude-rpm", "9000", "--can-channel", channel])  # 9,100 rpm read
        assert r.returncode == 0, r.stderr
        hb = node.wait_for("CTRL_HEARTBEAT", 3.0, pred=lambda v: v["state"] == SAFE_STOP)
        assert hb is not None and hb["reason"] == 7  # implausible_samples
        diag = node.wait_for("CTRL_DIAG", 1.0, pred=lambda v: v["bad_value"] >= 10)
        assert diag is not None
        node.seen.clear()
        node.pump(time.monotonic() + 0.3)
        cmds = [v for _, v in node.seen["VOLTAGE_CMD"]]
        assert len(cmds) > 50 and all(v["enable"] == 0 and v["voltage"] == 0.0 for v in cmds)


@pytest.mark.parametrize("late_every", [0, 2])
def test_the_safe_stop_reason_names_the_run_not_its_last_tick(late_every):
    """CI found it: on a loaded host some ticks of a run of implausible samples were
    merely late, the run's last tick was a late one, and the reason said samples_missing.
    A run of bad ticks holding any implausible sample ends in implausible_samples; a run of
    only missing ones in samples_missing."""
    cfg = DaemonConfig()
    h = NodeHarness(cfg)
    assert h.run_until(lambda n: n.state == RUNNING, cfg.loop.start_ticks + 20) <= cfg.loop.start_ticks + 2
    # implausible samples with a late (missing) one in between and last: 9,100 rpm read
    n = 0
    while h.node.state == RUNNING and n < 10:
        late = late_every and n % late_every == 0
        h.tick(speed=None if late else 9100.0)
        n += 1
    assert h.node.state == SAFE_STOP and h.node.reason == R_IMPLAUSIBLE, (h.node.state, h.node.reason)
    assert n == cfg.loop.missing_limit and h.node.counters.implausible_samples >= 1
    # only missing samples: the other reason
    h2 = NodeHarness(cfg)
    h2.run_until(lambda n: n.state == RUNNING, cfg.loop.start_ticks + 20)
    for _ in range(cfg.loop.missing_limit):
        h2.tick(speed=None)
    assert h2.node.state == SAFE_STOP and h2.node.reason == R_MISSING


def test_flood_on_ids_nobody_uses_never_reaches_the_loop(bus_env, channel, procs, tmp_path):
    """10,000 frames/s on IDs the stack does not consume: published filters keep every one
    of them out of the daemon's and the drive's Python (counted at the sender), and the
    loop ticks on through it. What the flood costs the loop's timing is a benchmark
    (scripts/bench/abuse.py: beside the flooder on another channel, same run), not this
    test: the flooder takes a core of two, and this VM's own stalls decide the rest."""
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}}, {})
    node.close()  # the test node would consume them: leave the flood to the stack
    report = tmp_path / "flood.json"
    fz = procs.start([sys.executable, str(ROOT / "scripts" / "fuzz_bus.py"), "--channel", channel, "--frames", "50000",
                      "--rate", "10000", "--ids", "unused", "--report", str(report)], name="flood")
    assert fz.wait(60) == 0
    assert procs.stop(daemon) == 0 and procs.stop(drive) == 0
    fr, d, r = json.loads(report.read_text()), json.loads(stats.read_text()), json.loads(tj.read_text())
    # two receivers, each spared every frame
    assert fr["bus"]["tx_filtered"] == 2 * fr["frames"]
    assert sum(d["codec_errors"].values()) == 0 and sum(r["codec_errors"].values()) == 0
    # the loop ran through the flood (5 s at 10,000/s: 2,500 ticks at 500 Hz) and the
    # drive answered it
    assert r["counters"]["syncs"] >= 2500 and d["counters"]["syncs"] >= 2500
    assert r["counters"]["missed_samples"] < r["counters"]["syncs"] / 2


def test_stale_samples_flooding_a_used_id_are_counted_and_never_used(bus_env, channel, procs, tmp_path):
    """Bus saturation on the IDs the daemon samples: after each SYNC the flooder sends 5
    DRIVE_ENCODER and 5 DRIVE_CURRENT frames carrying the previous SYNC's counter (the
    newest a broken or replaying node could have) with values the loop would act on: 0 rpm
    (a residual of ~100 rpm: a detection if one were taken, with the paper's policy that
    follows single samples) and 3 A. Every one counted stale; the loop stays RUNNING on the
    sensor with no detection, and the true speed stays on the reference (5 %, the
    tracking bound). ``auto_recover`` rides out a stall of this VM under the load (a
    SAFE_STOP for samples_missing is not what is tested here)."""
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}},
                                                 {"loop": {"auto_recover": True}})
    node.pump(time.monotonic() + 2.5)  # the 2 s ramp to 100 rpm
    node.clear()
    n = 0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:  # the test node floods and records what it hears
        msg = node.bus.recv(0.01)
        d = None if msg is None else node._record(msg)
        if d is None or d[0] != "SYNC":
            continue
        k_old = (d[1]["counter"] - 1) & 0xFFFF
        enc = C.encode("DRIVE_ENCODER", position=0, speed_meas=0.0, counter=k_old)
        cur = C.encode("DRIVE_CURRENT", current=3.0, voltage_applied=0.0, counter=k_old, current_limited=0,
                       voltage_saturated=0)
        for _ in range(5):
            node.bus.send(enc)
            node.bus.send(cur)
            n += 2
    node.pump(time.monotonic() + 0.5)
    # on the sensor throughout: never on the estimate, and a stop only for samples missing
    # (a stall of this VM under the flood; auto_recover takes it up again unless a second
    # one latches it within recover_holdoff_s)
    hbs = [v for _, v in node.seen["CTRL_HEARTBEAT"]]
    assert hbs and all(v["mode"] != 1 for v in hbs), hbs
    assert all(v["state"] == RUNNING or (v["state"] == SAFE_STOP and v["reason"] == 2) for v in hbs), hbs
    assert all(v["mode"] != 1 for _, v in node.seen["CTRL_STATUS"])
    # a 0 rpm sample taken would drive the motor above its reference; a stop (a stall of
    # this VM under the flood) can only slow it: no true speed above 105 rpm (5 %)
    truth = [v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]]
    assert len(truth) > 1000 and max(truth) < 105.0, max(truth)
    node.close()
    assert procs.stop(daemon) == 0
    r = json.loads(tj.read_text())
    assert n > 3000 and r["counters"]["stale_frames"] >= n  # every flood frame counted (plus any late real ones)
    assert r["counters"]["detections"] == 0


@pytest.mark.parametrize("cmd", ["clear", "estop"])
def test_gated_commands_are_refused_counted_and_reported_by_both_nodes(bus_env, channel, procs, tmp_path, cmd):
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, GATES_CLOSED_DRIVE, GATES_CLOSED_DAEMON)
    with node:
        for _ in range(3):
            assert run_cli([cmd, "--can-channel", channel]).returncode == 0
        d2 = node.wait_for("DRIVE_DIAG2", 2.0, pred=lambda v: v["refused_ctrl"] >= 3)
        cd = node.wait_for("CTRL_DIAG", 2.0, pred=lambda v: v["refused"] >= 3)
        assert d2 is not None and cd is not None
        # not obeyed: running and enabled. A stall of this machine while the tools start
        # may stop the loop on samples missing (a fresh-clone CI run), which auto_recover
        # takes up (GATES_CLOSED_DAEMON); an obeyed ESTOP holds under it, and the drive's
        # latches: neither would come back
        hb = node.wait_for("CTRL_HEARTBEAT", 5.0, pred=lambda v: v["state"] == RUNNING)
        dhb = node.wait_for("DRIVE_HEARTBEAT", 5.0, pred=lambda v: v["state"] == 1)
    assert hb is not None and dhb is not None
    stops = set(re.findall(r"SAFE_STOP: (\w+)", Path(daemon.log_path).read_text()))
    assert stops <= {"samples_missing"}, stops
    assert "ESTOP: 0 V" not in Path(drive.log_path).read_text()  # what an obeyed ESTOP logs


def test_nothing_of_the_stack_listens_on_a_network_address(bus_env, channel, procs, tmp_path):
    node, drive, daemon, stats, tj = start_stack(procs, tmp_path, channel, {}, {})
    node.close()
    out = subprocess.run(["ss", "-Htulnp"], capture_output=True, text=True).stdout
    ours = [ln for ln in out.splitlines() if f"pid={drive.pid}," in ln or f"pid={daemon.pid}," in ln]
    assert ours == [], ours


def test_one_minute_soak_loses_nothing_and_grows_nothing(tmp_path):
    """CI's soak (the 30-minute figures are in docs/reliability.md): the full stack with an abrupt
    fault every 15 s, each cleared after 4 s. What it measures it asserts, sample-exact
    from its own recording (scripts/soak.py reads it back): every fault's first sample
    switched to the estimate within 2 samples (the promise of the two-tick test,
    tests/test_daemon.py), none found the feedback already on the estimate, no switch to
    the estimate without a fault, and no SAFE_STOP but for samples missing, each after
    loop.missing_limit of them in a row (a stall of this machine is a stop's cause, and
    the stop is then the promised reaction: auto_recover takes it up); descriptors
    constant; RSS within 3 MB of its start (the ring-creep defect it once found grew the
    RSS by 4.8 MB a minute: the 10.5 MB ring touched over its 131 s lap); and its minute
    of recording complete (every sample of every stream, one row per period, 0 dropped)."""
    from tests.support.rrd import STREAMS, TRUE_SPEED, read_rrd

    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "soak.py"), "--minutes", "1", "--every", "15",
                        "--out", str(tmp_path / "soak")], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout)
    assert res["alive_at_end"] == {"daemon": True, "drive": True}
    rec = res["recording"]
    assert res["injections"] >= 3 and rec["onsets"] == res["injections"], (res["injections"], rec)
    assert rec["already_on_estimate"] == 0 and all(d is not None and d <= 2 for d in rec["switch_samples"]), rec
    assert rec["spontaneous_switches"] == [], rec
    stops = re.findall(r"SAFE_STOP: (\w+)", (tmp_path / "soak" / "daemon.log").read_text())
    assert set(stops) <= {"samples_missing"}, stops
    assert len(rec["safe_stops"]) == len(stops) and all(x["missing_in_row"] >= rec["missing_limit"]
                                                        for x in rec["safe_stops"]), (stops, rec["safe_stops"])
    for name in ("daemon", "drive"):
        assert res["growth"][name]["fds"] == 0, res["growth"]
        assert res["growth"][name]["rss_kb"] < 3 * 1024, res["growth"]
    assert res["telemetry"]["dropped"] == 0
    assert res["cycles"] > 0.8 * 60 / 0.002
    rows, _t_max = read_rrd(tmp_path / "soak" / "soak.rrd")
    pushed = res["telemetry"]["pushed"]
    assert pushed >= 30000
    for e in STREAMS:
        assert rows["/" + e] == pushed, (e, rows["/" + e], pushed)
    assert rows["/" + TRUE_SPEED] > 0.9 * pushed  # DRIVE_TRUTH matched by counter


@pytest.mark.parametrize("yaml_text,needle", [
    ("loop: [1, 2\n", "invalid YAML at line"),
    ("loop:\n  misssing_limit: 3\n", "did you mean 'missing_limit'?"),
    ("loop:\n  missing_limit: three\n", "loop.missing_limit: 'three' is not allowed"),
    ("loop:\n  max_current_a: 0\n", "loop.max_current_a: 0.0 is out of range"),
    ("security:\n  accept_remote_commands: perhaps\n", "security.accept_remote_commands: 'perhaps' is not allowed"),
    ("telemetry:\n  rerun: upload\n", "telemetry.rerun: 'upload' is not allowed"),
    # every time, current and voltage key ends in its unit: an old name is refused naming the new one
    ("loop:\n  collect_window: 0.001\n",
     "loop.collect_window: renamed (allowed: loop.collect_window_s, the same value)"),
    ("core:\n  period: 0.002\n", "core.period: renamed (allowed: core.period_s"),
    ("core:\n  model:\n    i_max: 4\n", "core.model.i_max: renamed (allowed: core.model.max_current_a"),
])
def test_daemon_config_errors_of_every_kind_are_one_line_exit_2(tmp_path, yaml_text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml_text)
    assert_one_line_error(run_cli(["run", "--config", str(path)]), needle)


@pytest.mark.parametrize("args,needle", [
    (["run", "--config", "/nonexistent/x.yaml"], "config file not found"),
    (["run", "--bogus"], "unrecognized arguments"),
    (["drive", "--stats-json"], "expected one argument"),
    (["inject", "abrupt", "--magnitude-rpm", "lots"], "--magnitude-rpm"),
    (["inject", "abrupt", "--magnitude", "3"], "--magnitude: renamed --magnitude-rpm"),
    (["status", "--listen", "-1"], "--listen: -1 is out of range"),
    # one name for one thing across the CLIs: an old name is refused naming the new one
    (["run", "--timing-json", "x.json"], "--timing-json: renamed --stats-json"),
    (["experiment", "paper", "--jobs", "2"], "--jobs: renamed --workers"),
    (["sim", "--scenario", "abrupt"], "--scenario: renamed the first argument: smofc sim NAME"),
    (["run", "--preset", "best"], "--preset: 'best' is not allowed (allowed: one of robust, paper)"),
])
def test_cli_argument_errors_are_one_line_exit_2(args, needle):
    assert_one_line_error(run_cli(args), needle)


def test_a_current_spike_is_refused_as_implausible():
    """A sample whose current no healthy ADC gives (30 A > its 10 A full scale) is not fed
    to the observer; counted, treated like a missing sample; the command stays finite."""
    h = NodeHarness()
    h.run_until(lambda n: n.state == RUNNING, 80)
    cmd = h.tick(current=30.0)
    assert h.node.counters.implausible_samples == 1 and h.node.supervisor.missing_in_row == 1
    assert h.node.out is None and math.isfinite(cmd["voltage"])
