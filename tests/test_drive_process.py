"""`smofc drive` as a real process on the local bus; the test plays controller and tool."""

from __future__ import annotations

import math
import os
import signal
import statistics
import struct
import sys
import time

import can
import cantools
import pytest

from hw.faults import incipient_offset
from smofc_protocol.addressing import DBC_PATH
from smofc_protocol.protocol import multiframe
from tests.support.common import SMOFC, assert_one_line_error, run_cli, wait_for, write_config
from tests.support.stack import NO_FRICTION, start_drive

RPM = 60 / (2 * math.pi)
#: one encoder count over a 2 ms sample at 40,000 counts/rev, rpm
COUNT_RPM = 60.0 / 40000 / 0.002


def _answered(node, samples):
    node.pump(time.monotonic() + 0.3)
    enc = {v["counter"] for _, v in node.seen["DRIVE_ENCODER"]}
    cur = {v["counter"] for _, v in node.seen["DRIVE_CURRENT"]}
    sent = {s.counter for s in samples}
    return sent - enc, sent - cur


def test_drive_answers_every_sync_with_its_counter(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel)
    with node:
        samples = node.run_sync(2.0, voltage=lambda k, s: 2.0, counter0=65000)  # crosses the wrap
        t_end = time.monotonic()
        missing_enc, missing_cur = _answered(node, samples)
        assert len(samples) == 1000
        assert not missing_enc and not missing_cur
        # answers carry exactly the SYNC's counter, one of each per SYNC
        enc = [v["counter"] for _, v in node.seen["DRIVE_ENCODER"]]
        assert len(enc) == len(set(enc)) == 1000
        assert _states_between(node, samples[100].t, t_end) == {1}  # ENABLED while commanded
    assert procs.stop(p) == 0  # SIGTERM: clean exit


def test_open_loop_steady_speed_over_the_bus(bus_env, channel, procs, tmp_path):
    """Friction and ripple off: DRIVE_TRUTH settles at Kt V / (R B + Kt Kb) within 0.5 %."""
    p, node = start_drive(procs, tmp_path, channel, {"plant": NO_FRICTION})
    with node:
        samples = node.run_sync(2.5, voltage=lambda k, s: 6.0)
    truth = [s.frames["DRIVE_TRUTH"]["speed_true"] for s in samples[-50:] if "DRIVE_TRUTH" in s.frames]
    assert len(truth) > 25
    expected = 0.0612 * 6.0 / (1.01 * 1e-4 + 0.0612 * 0.0612) * RPM
    assert statistics.mean(truth) == pytest.approx(expected, rel=0.005)
    meas = [s.frames["DRIVE_ENCODER"]["speed_meas"] for s in samples[-50:] if "DRIVE_ENCODER" in s.frames]
    assert statistics.mean(meas) == pytest.approx(expected, rel=0.005)


def test_watchdog_zeroes_the_voltage_and_latches(bus_env, channel, procs, tmp_path):
    """cmd_timeout_s 60 ms here (30 periods): the test's own Python loop must not trip it
    while commanding; the 20 ms default is checked with exact times in test_drive_node."""
    p, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.06}})
    n_on = 250
    with node:
        samples = node.run_sync(1.0, voltage=lambda k, s: 3.0, send_cmd=lambda k: k < n_on)
        after = [s.frames["DRIVE_CURRENT"]["voltage_applied"] for s in samples[n_on:] if "DRIVE_CURRENT" in s.frames]
        # cmd_timeout_s = 30 periods: at most 30 (+1 for the SYNC in flight) samples after
        # the last command may still show the held voltage, then 0 V for good. SYNCs
        # never come faster than one a period, so a count is a time bound.
        live = [k for k, v in enumerate(after) if v != 0.0]
        assert after[0] == pytest.approx(3.0, abs=0.01)
        assert live == list(range(len(live))) and len(live) <= 31
        assert all(v == 0.0 for v in after[len(live):]) and len(after) - len(live) > 50
        hb = node.wait_for("DRIVE_HEARTBEAT", 1.0)
        assert hb["state"] == 2 and hb["watchdog_trips"] == 1  # WATCHDOG, latched

        # Commands with enable = 1 alone do not release the latch ...
        s2 = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=1000)
        v2 = [s.frames["DRIVE_CURRENT"]["voltage_applied"] for s in s2 if "DRIVE_CURRENT" in s.frames]
        assert len(v2) > 50 and all(v == 0.0 for v in v2)
        assert node.wait_for("DRIVE_HEARTBEAT", 1.0)["state"] == 2
        # ... an acknowledgement (enable = 0) does, and then enable = 1 drives again.
        node.run_sync(0.05, enable=0, counter0=2000)
        s3 = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=3000)
        last = [x for x in s3 if "DRIVE_CURRENT" in x.frames][-1]  # the last answered one
        assert last.frames["DRIVE_CURRENT"]["voltage_applied"] == pytest.approx(3.0, abs=0.01)
        # (heartbeats heard while commanded: once we stop, the watchdog trips again)
        assert _states_between(node, s3[60].t, s3[-1].t) == {1}


def _states_between(node, t0: float, t1: float) -> set[int]:
    return {v["state"] for t, v in node.seen["DRIVE_HEARTBEAT"] if t0 < t < t1}


def procs_start_inject(args, channel):
    import subprocess

    return subprocess.Popen(SMOFC + ["inject", *args, "--can-channel", channel],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())


def _pairs(samples) -> list[tuple[float, float, float]]:
    """(time, speed_meas, speed_true) of each sample with both frames."""
    return [(s.t, s.frames["DRIVE_ENCODER"]["speed_meas"], s.frames["DRIVE_TRUTH"]["speed_true"])
            for s in samples if "DRIVE_ENCODER" in s.frames and "DRIVE_TRUTH" in s.frames]


def _effect_run(procs, tmp_path, channel, args, voltage=lambda k, s: 3.0, duration=3.5):
    """The drive spun up for 0.8 s, then ``smofc inject ARGS`` started and ``duration`` s
    more; returns the samples of the spin-up (all before the injection: its process is
    started after them), those after, and the last heartbeat."""
    p, node = start_drive(procs, tmp_path, channel)
    with node:
        before = node.run_sync(0.8, voltage=voltage)  # spin up
        inj = procs_start_inject(args, channel)
        procs.procs.append(inj)
        samples = node.run_sync(duration, voltage=voltage, counter0=1000)
        out, err = inj.communicate(timeout=10)
        hb = node.wait_for("DRIVE_HEARTBEAT", 1.0)
    assert inj.returncode == 0, err
    assert out.startswith("injected"), (out, err)
    return _pairs(before), _pairs(samples), hb


def _onset(pairs, pred):
    for k, (_t, m, w) in enumerate(pairs):
        if pred(m, w):
            return k
    raise AssertionError("the fault never showed in speed_meas")


@pytest.mark.parametrize(
    "kind,args,check",
    [
        ("abrupt", ["abrupt"], lambda tail: all(m == 0.0 for _, m, w in tail) and min(w for *_, w in tail) > 100),
        (
            "abrupt-offset",
            ["abrupt", "--magnitude-rpm", "80"],
            lambda tail: all(abs(m - w - 80) < 2 * COUNT_RPM for _, m, w in tail),
        ),
        ("gain", ["gain", "--g", "0.5"], lambda tail: all(abs(m - 0.5 * w) < 2 * COUNT_RPM for _, m, w in tail)),
        ("drift", ["drift", "--rate-rpm-s", "100"], None),
        ("noise", ["noise", "--rms-rpm", "40"], None),
        ("intermittent", ["intermittent", "--magnitude-rpm", "120", "--on-s", "0.15", "--off-s", "0.15", "--seed", "3"],
         None),
        ("stuck", ["stuck"], None),
    ],
)
def test_each_fault_kind_shows_in_speed_meas(bus_env, channel, procs, tmp_path, kind, args, check):
    voltage = (lambda k, s: 3.0 + 2.0 * math.sin(k * 0.004)) if kind == "stuck" else (lambda k, s: 3.0)
    before, pairs, hb = _effect_run(procs, tmp_path, channel, args, voltage=voltage)
    # Healthy: within two encoder counts; when the speed swings (stuck), the windowed
    # reading also lags the instantaneous truth by |dw/dt| window/2 (~600 rpm/s x 1 ms).
    tol = 2 * COUNT_RPM + (1.0 if kind == "stuck" else 0.0)
    healthy = lambda m, w: abs(m - w) < tol  # noqa: E731
    # The last 50 of the spin-up: before the injection's process was started. (The first 50
    # after its start were taken for healthy once; under SCHED_FIFO the drive's answers
    # carried a fault 22 ms into them: how long a CLI takes to inject is no bound.)
    assert len(before) > 200 and all(healthy(m, w) for _, m, w in before[-50:]), \
        "the reading was faulty before the injection"
    code = {"abrupt": 1, "abrupt-offset": 1, "intermittent": 3, "drift": 4, "gain": 5, "noise": 6, "stuck": 7}[kind]
    assert hb["fault_kind"] == code
    if check is not None:
        k0 = _onset(pairs, lambda m, w: not healthy(m, w))
        tail = pairs[k0 + 1:]
        assert len(tail) > 200
        bad = [(n, round(m - w, 2)) for n, x in enumerate(tail) if not check([x]) for _, m, w in [x]]
        assert not bad, f"onset at sample {k0}; samples against the fault's signature: {bad[:10]}"
    elif kind == "drift":
        k0 = _onset(pairs, lambda m, w: m - w > 5)
        t, d = zip(*[(t, m - w) for t, m, w in pairs[k0:]])
        slope = statistics.linear_regression(t, d).slope
        assert slope == pytest.approx(100.0, rel=0.05)  # rpm/s; 5 %: test-clock jitter of the sample times
    elif kind == "noise":
        k0 = _onset(pairs, lambda m, w: abs(m - w) > 10)
        d = [m - w for _, m, w in pairs[k0:]]
        assert statistics.pstdev(d) == pytest.approx(40.0, rel=0.15) and abs(statistics.mean(d)) < 10
    elif kind == "intermittent":
        k0 = _onset(pairs, lambda m, w: m - w > 60)
        on = [m - w > 60 for _, m, w in pairs[k0:]]
        toggles = sum(1 for a, b in zip(on, on[1:]) if a != b)
        assert toggles >= 4 and 0.2 < sum(on) / len(on) < 0.8
        assert all(abs(m - w - 120) < 2 * COUNT_RPM or abs(m - w) < 2 * COUNT_RPM for _, m, w in pairs[k0:])
    elif kind == "stuck":
        k0 = _onset(pairs, lambda m, w: abs(m - w) > 20)
        held = {m for _, m, w in pairs[k0:]}
        truth = [w for *_, w in pairs[k0:]]
        assert len(held) == 1 and max(truth) - min(truth) > 100


def test_incipient_fault_follows_eq3(bus_env, channel, procs, tmp_path):
    """F = U/Sf (e^(Sf tau) - 1) within 2 % (the issue) plus two encoder counts (quantisation).
    The onset is not known to the test (the CLI's start-up time): it is estimated from the
    data, which leaves the shape, the rate and the amplitude to check."""
    sf, u = 1.0, 20.0
    _, pairs, hb = _effect_run(procs, tmp_path, channel, ["incipient", "--slope", str(sf), "--u", str(u)],
                               duration=3.5)
    assert hb["fault_kind"] == 2
    big = [(t, m - w) for t, m, w in pairs if m - w > 20]
    assert len(big) > 300
    t0 = statistics.median(t - math.log(1 + f * sf / u) / sf for t, f in big)
    checked = 0
    for t, m, w in pairs:
        f_model = incipient_offset(sf, u, t - t0)
        if f_model > 10:
            assert abs((m - w) - f_model) <= 0.02 * f_model + 2 * COUNT_RPM
            checked += 1
    assert checked > 300


def _inject_while_commanding(procs, node, channel, args, duration=1.2, counter0=0):
    """Run `smofc inject` while the test keeps commanding: (returncode, stderr, samples)."""
    inj = procs_start_inject(args, channel)
    procs.procs.append(inj)
    samples = node.run_sync(duration, voltage=lambda k, s: 3.0, counter0=counter0)
    out, err = inj.communicate(timeout=10)
    return inj.returncode, out + err, samples


def test_clear_restores_the_reading(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel)
    with node:
        node.run_sync(0.5, voltage=lambda k, s: 3.0)
        rc, text, _ = _inject_while_commanding(procs, node, channel, ["abrupt"], counter0=500)
        assert rc == 0, text
        s1 = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=2000)
        m1 = [s.frames["DRIVE_ENCODER"]["speed_meas"] for s in s1 if "DRIVE_ENCODER" in s.frames]
        assert len(m1) > 50 and all(m == 0.0 for m in m1)
        rc, text, _ = _inject_while_commanding(procs, node, channel, ["clear"], counter0=3000)
        assert rc == 0, text
        s2 = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=5000)
        m2 = [s.frames["DRIVE_ENCODER"]["speed_meas"] for s in s2 if "DRIVE_ENCODER" in s.frames]
        assert len(m2) > 50 and all(m > 100 for m in m2)
        assert node.wait_for("DRIVE_HEARTBEAT", 1.0)["fault_kind"] == 0


def test_injection_is_refused_when_not_allowed(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel, {"drive": {"allow_fault_injection": False}})
    with node:
        node.run_sync(0.5, voltage=lambda k, s: 3.0)
        rc, text, _ = _inject_while_commanding(procs, node, channel, ["abrupt"], counter0=500)
        assert rc == 1 and "refused" in text
        s = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=2000)
        assert min(x.frames["DRIVE_ENCODER"]["speed_meas"] for x in s if "DRIVE_ENCODER" in x.frames) > 50
        diag = node.wait_for("DRIVE_DIAG", 1.0)
        assert diag["refused_inject"] == 1
        assert node.wait_for("DRIVE_HEARTBEAT", 1.0)["fault_kind"] == 0  # the sensor is untouched


def test_bad_frames_on_every_consumed_id_are_counted_and_ignored(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel)
    c = node.codec
    raw = lambda name, data: can.Message(arbitration_id=c.ids[name], data=data, is_extended_id=False)  # noqa: E731
    bad_length = [raw("SYNC", b"\x01"), raw("VOLTAGE_CMD", bytes(3)), raw("FAULT_INJECT", bytes(2)),
                  raw("CTRL_COMMAND", bytes(5)), raw("SYNC", bytes(8))]
    bad_value = [raw("VOLTAGE_CMD", (150000).to_bytes(3, "little") + b"\x00\x00\x01"),  # 150 V
                 raw("FAULT_INJECT", b"\x01\x00\x00\x00" + struct.pack("<f", float("nan"))),
                 raw("FAULT_INJECT", b"\x02\x00\x00\x00" + struct.pack("<f", float("inf")))]
    unknown_kind = [raw("FAULT_INJECT", b"\x0f" + bytes(7)),  # mux 15
                    raw("FAULT_INJECT", b"\x00\x63" + bytes(6)),  # kind 99
                    raw("CTRL_COMMAND", b"\x07\x00")]  # command 7
    with node:
        node.run_sync(0.3, voltage=lambda k, s: 3.0)
        for rep in range(20):
            for m in bad_length + bad_value + unknown_kind:
                node.bus.send(m)
            samples = node.run_sync(0.02, voltage=lambda k, s: 3.0, counter0=100 + rep * 10)
        missing_enc, missing_cur = _answered(node, samples)
        assert not missing_enc and not missing_cur
        s = node.run_sync(0.3, voltage=lambda k, s: 3.0, counter0=1000)
        # the last answered sample (a late answer under load is timing, checked elsewhere)
        last = [x for x in s if "DRIVE_CURRENT" in x.frames][-1]
        assert last.frames["DRIVE_CURRENT"]["voltage_applied"] == pytest.approx(3.0, abs=0.01)
        diag = node.wait_for("DRIVE_DIAG", 1.0)
        hb = node.wait_for("DRIVE_HEARTBEAT", 1.0)
    assert diag["bad_length"] == 20 * len(bad_length)
    assert diag["bad_value"] == 20 * len(bad_value)
    assert diag["unknown_kind"] == 20 * len(unknown_kind)
    assert hb["fault_kind"] == 0
    assert _states_between(node, s[60].t, s[-1].t) == {1}  # never tripped, never left ENABLED


def test_estop_and_clear(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel)
    with node:
        node.run_sync(0.2, voltage=lambda k, s: 3.0)
        node.send("CTRL_COMMAND", command=2, target=2)  # ESTOP the drive
        s = node.run_sync(0.2, voltage=lambda k, s: 3.0, counter0=200)
        va = [x.frames["DRIVE_CURRENT"]["voltage_applied"] for x in s[3:] if "DRIVE_CURRENT" in x.frames]
        assert len(va) > 30 and all(v == 0.0 for v in va)
        assert node.wait_for("DRIVE_HEARTBEAT", 1.0)["state"] == 3
        node.send("CTRL_COMMAND", command=1, target=0)  # CLEAR
        s = node.run_sync(0.2, voltage=lambda k, s: 3.0, counter0=400)
        # the last answered sample (a late answer under load is timing, checked elsewhere)
        last = [x for x in s if "DRIVE_CURRENT" in x.frames][-1]
        assert last.frames["DRIVE_CURRENT"]["voltage_applied"] == pytest.approx(3.0, abs=0.01)


def test_can_logger_records_a_run_that_cantools_decodes(bus_env, channel, procs, tmp_path):
    p, node = start_drive(procs, tmp_path, channel)
    log_file = tmp_path / "run.log"
    chan_dir = bus_env / channel
    logger = procs.start([sys.executable, "-m", "can.logger", "-i", "localbus", "-c", channel, "-f", str(log_file)],
                         name="logger")
    assert wait_for(lambda: len(list(chan_dir.glob("*.sock"))) == 3, 15.0), "the logger did not join"
    with node:
        # A node that joins gets the drive's frames from the drive's next maintain() on
        # (between its ticks, never inside an answer): 0.5 s of ticks first (500 frames,
        # more than one drain of the drive's queue even if it stalls), then the run whose
        # every frame the log must hold.
        node.run_sync(0.5, voltage=lambda k, s: 2.0, counter0=6000)
        samples = node.run_sync(1.0, voltage=lambda k, s: 2.0, counter0=7000)
        node.pump(time.monotonic() + 0.3)
    procs.stop(logger, sig=signal.SIGINT)
    db = cantools.database.load_file(str(DBC_PATH))
    names, sync_counters, enc_counters = set(), set(), set()
    for msg in can.LogReader(str(log_file)):
        d = db.decode_message(msg.arbitration_id, msg.data)
        m = db.get_message_by_frame_id(msg.arbitration_id).name.removesuffix("_N1")  # node 1's, by its DBC name
        names.add(m)
        if m == "SYNC":
            sync_counters.add(d["counter"])
        if m == "DRIVE_ENCODER":
            enc_counters.add(d["counter"])
    assert {"SYNC", "VOLTAGE_CMD", "DRIVE_ENCODER", "DRIVE_CURRENT", "DRIVE_TRUTH", "DRIVE_HEARTBEAT"} <= names
    sent = {s.counter for s in samples}
    assert sent <= sync_counters and sent <= enc_counters


@pytest.mark.parametrize(
    "yaml_text,needle",
    [
        ("plant:\n  motr: {}\n", "plant.motr: unknown key (allowed: motor, friction, ripple, loads, amplifier, "
                                 "thermal, scale, substep_us); did you mean 'motor'?"),
        ("plant:\n  motor:\n    R: fast\n", "plant.motor.R: 'fast' is not allowed (allowed: a number > 0 (ohm))"),
        ("plant:\n  motor:\n    R: -1\n", "plant.motor.R: -1.0 is out of range (allowed: a number > 0 (ohm))"),
        ("drive:\n  cmd_timeout_s: 0\n", "drive.cmd_timeout_s: 0.0 is out of range"),
        ("sensors:\n  adc_bits: 4\n", "sensors.adc_bits: 4 is out of range (allowed: an integer >= 8 and <= 24 (bit))"),
        ("plant: [1, 2\n", "invalid YAML at line"),
        ("drive:\n  allow_fault_injection: maybe\n", "drive.allow_fault_injection: 'maybe' is not allowed (allowed: "
                                                     "true or false)"),
        ("plant:\n  loads:\n    - {kind: kick}\n", "plant.loads[0].kind: 'kick' is out of range (allowed: one of step, "
                                                   "pulse, periodic)"),
        ("can:\n  channel: x\n", "can.interface: None is not allowed"),
        # an old name is refused naming the new one (realtime: the daemon's shape)
        ("drive:\n  realtime_priority: 70\n", "drive.realtime_priority: renamed (allowed: realtime.priority"),
        ("drive:\n  cmd_timeout: 0.02\n", "drive.cmd_timeout: renamed (allowed: drive.cmd_timeout_s"),
        ("plant:\n  amplifier:\n    v_max: 24\n", "plant.amplifier.v_max: renamed (allowed: "
                                                   "plant.amplifier.max_voltage_v"),
    ],
)
def test_config_errors_are_one_line_and_exit_2(tmp_path, yaml_text, needle):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml_text)
    assert_one_line_error(run_cli(["drive", "--config", str(cfg)]), needle)


def test_missing_config_file_and_bad_arguments(tmp_path):
    r = run_cli(["drive", "--config", str(tmp_path / "nope.yaml")])
    assert r.returncode == 2 and "config file not found" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli(["inject", "incipient", "--slope", "-1", "--u", "1"])
    assert r.returncode == 2 and "incipient.slope: -1.0 is out of range" in r.stderr
    r = run_cli(["inject", "gain", "--g", "nan"])
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    r = run_cli(["inject", "incipient", "--slope", "0.3"])
    assert r.returncode == 2 and "--u" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_shipped_config_is_the_builtin_default():
    from hw.config import DriveConfig
    from smofc_common.config import load

    assert load(DriveConfig, "configs/drive.yaml") == load(DriveConfig, None)


@pytest.mark.vcan
def test_drive_over_socketcan_vcan0(vcan0, procs, tmp_path):
    """The production path: the same drive with the can: section of configs/can-socketcan.yaml
    answers every SYNC (it answered none: every frame on vcan0 was taken as its own)."""
    from tests.support.common import GUEST, START_S
    from tests.support.bus_node import BusNode
    from tests.support.guest import GUEST_TIMING, PERIOD

    # in the guest (Python 17-25x slower) the drive runs as in the stack there, and this
    # test's own SYNC master at the stack's period there (tests/test_socketcan.py)
    extra = GUEST_TIMING["drive"] if GUEST else {}
    cfg = write_config(tmp_path, "drive.yaml", {"can": {"interface": "socketcan", "channel": vcan0}, **extra})
    procs.start(SMOFC + ["drive", "--config", str(cfg)], name="drive")
    with BusNode(vcan0, interface="socketcan") as node:
        assert node.wait_for("DRIVE_HEARTBEAT", START_S) is not None
        samples = node.run_sync(1.0 if not GUEST else 6.0, voltage=lambda k, s: 2.0, period=PERIOD)
        missing_enc, missing_cur = _answered(node, samples)
        assert samples and not missing_enc and not missing_cur, (len(samples), len(missing_enc), len(missing_cur))


def test_multiframe_helper_matches_the_cli_framing():
    """What `smofc inject` sends is what any CAN tool can build from the DBC."""
    from smofc_protocol.protocol import Codec

    c = Codec()
    frames = multiframe(c, "FAULT_INJECT", 1, {"kind": 2, "delay": 0.0}, [0.3, 1.0])
    assert [f.arbitration_id for f in frames] == [0x301] * 3  # node 1's: 0x300 + node
    assert frames[0].data[0] == 0x10 and frames[0].data[1] == 2 and frames[0].data[2] == 2
