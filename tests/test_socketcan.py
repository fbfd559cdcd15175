"""The whole stack on SocketCAN (vcan0): the shipped configs with only their can: section
swapped for configs/can-socketcan.yaml's, every tool over ``interface: socketcan``.

Where this kernel has no vcan, scripts/test.sh runs this module in an emulated guest
(scripts/vm/run.sh). Python runs ~17x slower there, so in the guest (SMOFC_GUEST=1) the
loop runs at the period the guest holds, measured over 40 s with this test's tap reading
every frame: 20 ms (2 overruns in 2,000 ticks; 10 ms lost 3-5 % of its cycles).
``GUEST_TIMING`` scales what goes with the period: its collect window, the detector's
allowances (``GUEST_FDI``), the drive's
watchdog (0.6 s: 30 periods, past the daemon's 25 missing samples, so the daemon stops
first), the drive heartbeat's timeout (2 s, not 0.35: a guest on a loaded host stopped
on drive_heartbeat_lost between two tests), and room for the guest's stalls while a tool
starts (25 missing samples, 0.5 s, before SAFE_STOP: a guest stalled the drive's answers
for 10 periods while `smofc inject clear` started, and the 10 first chosen, the
native default, stopped the loop); the drive and the daemon run under
SCHED_FIFO at the shipped units' priorities (70, 80), since a tool starting beside the
loop otherwise takes the guest's CPU from it for over 100 ms (measured: `smofc status`
stopped the loop on missing samples); the
plant's sub-step is 1 ms, not 50 us, waiting for the cycle's command (5-20 ms to come there)
the drive integrates 5 ms behind now and wakes that often, not every millisecond (three
drives under SCHED_FIFO waking every millisecond took both guest CPUs: twice in this day's
CI runs every drive of the three-axis test stalled for over 1.5 s and tripped its watchdog),
and the drive latches its sample 5 ms before the SYNC, not 2 (measured side by side in one
guest, scripts/bench/guest_period.py: 1 overrun in 1,500 ticks, SYNC -> answers p99 7.0 ms,
the drive at 0.46 of a CPU, against 10 overruns, 10.8 ms and 0.71 at 200 us and 2 ms; the
guest's Python runs 17-25x slower than here, from day to day). The speed bounds there are drawn in exact time at
that period and sub-step (at the bounds below). On a kernel with vcan0
the shipped configs run unchanged at 2 ms with the local-bus tests' bounds. The loop's
timing claims are those of the native benchmarks; these tests are about function.

One stack for the module, used in order: tracking, faults, tools, logs, then what
breaks it (the bus lost, the daemon killed, the drive killed)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from smofc_common.config import deep_merge
from tests.support.common import GUEST, ROOT, SMOFC, START_S, Procs, require_vcan0, wait_for
from smofc_protocol.protocol import Codec, multiframe
from tests.support.bus_node import BusNode
from tests.support.guest import GUEST_TIMING, PERIOD

pytestmark = pytest.mark.vcan

CAN = yaml.safe_load((ROOT / "configs" / "can-socketcan.yaml").read_text())["can"]
SC = ["--can-interface", CAN["interface"], "--can-channel", CAN["channel"]]
RUNNING, SAFE_STOP = 2, 3
DRIVE_ESTOP, DRIVE_WATCHDOG = 3, 2
#: a tool's run: its start (imports) and its own listening
TOOL_S = 120.0 if GUEST else 30.0
#: how late the tap may read a state's heartbeat, s, past the state's own bound (which is
#: judged by the frames' bus stamps: BusNode.wait_for). In the guest the tap shares two
#: emulated CPUs with the stack's SCHED_FIFO processes (it runs below them,
#: tests/support/guest.py): at normal priority, in a CI run, it had not yet read the
#: SAFE_STOP heartbeats sent 2.4 s after an ESTOP when the 5 s of its wait, which began
#: with ~20 s of a tool's run still to read, were over
TAP_LAG_S = 30.0 if GUEST else 2.0
#: the true speed's bound, fault-free on the sensor: 10 % of the reference at 2 ms (the
#: local-bus stack test, tests/test_daemon.py); in the guest 1.5x the worst in exact time at
#: its timing with its overruns: scripts/bench/skipped_cycles.py --seeds 10 (the node and
#: the drive's plant at 20 ms, 1 ms sub-step, 10 % of ticks preceded by 1-3 skipped
#: cycles, about as often as the guest's loop overruns) keeps it within 80.5-119.6 rpm
#: (94.0-106.6 without the skips; the simulator at the guest's latency, smofc sim
#: fault-free --seed N --set core.period_s=0.02 --set plant.substep_us=1000 --set
#: command_delay_us=4300, within 10.7 rpm over seeds 1-3)
TRACK_BOUND_RPM = 29.4 if GUEST else 10.0
#: on the estimate after an abrupt fault: 5 % at 2 ms (tests/test_daemon.py; the
#: simulator's dip is 2.4 %). In the guest the test is of function, not of quality: the
#: switch holds and the motor neither stops nor runs away, every true-speed sample within
#: the reference's own size of it and their mean within 10 %. Without the switch the
#: loop drives a sensor reading 0 rpm to the voltage limit: 3,600 rpm in the simulator at
#: the guest's period, sub-step and 8 ms latency (0 detections, mean 3,143 rpm). The
#: simulator's worst with the switch there is 36 rpm, but an emulated guest's loop misses
#: samples and overruns in a way the simulator does not model (a guest at 7.8 ms SYNC ->
#: command and ~500 overruns in 4 minutes swung 30-163 rpm): a bound drawn from the
#: simulator there measured the emulator's day. The quality bound is the native one.
ABRUPT_BOUND_RPM = 100.0 if GUEST else 5.0
ABRUPT_MEAN_RPM = 10.0 if GUEST else 5.0
#: the incipient fault's growth rate: F = U/Sf (e^(Sf t) - 1) must stay under
#: loop.max_speed_rpm (6,000) until `smofc inject clear` arrives, which a tool's start
#: delays by ~25 s in the guest: Sf 0.1 gives 1,600 rpm at 35 s (Sf 1.0 passed 6,000 in 9 s)
INCIPIENT_SLOPE = "0.1" if GUEST else "1.0"


def _config(shipped: str, role: str, tmp) -> str:
    data = yaml.safe_load((ROOT / "configs" / shipped).read_text())
    data["can"] = dict(CAN)
    if GUEST:
        data = deep_merge(data, GUEST_TIMING[role])
    path = tmp / shipped
    path.write_text(yaml.safe_dump(data))
    return str(path)


def tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(SMOFC + list(args) + SC, capture_output=True, text=True, cwd=ROOT, timeout=TOOL_S,
                          env=os.environ.copy())


class Stack:
    def __init__(self, tmp):
        self.tmp = tmp
        self.procs = Procs(tmp)
        self.drive_cfg = _config("drive.yaml", "drive", tmp)
        self.daemon_cfg = _config("default.yaml", "daemon", tmp)
        self.node = BusNode(CAN["channel"], interface=CAN["interface"], raw=True)
        self.drive = self.daemon = None

    def start_drive(self):
        self.drive = self.procs.start(SMOFC + ["drive", "--config", self.drive_cfg, "--stats-json",
                                               str(self.tmp / "drive-stats.json")], name="drive")
        assert self.node.wait_for("DRIVE_HEARTBEAT", START_S) is not None, self.log(self.drive)

    def start_daemon(self, *extra: str):
        self.daemon = self.procs.start(SMOFC + ["run", "--config", self.daemon_cfg, "--stats-json",
                                                str(self.tmp / "timing.json"), *extra], name="daemon")
        self.wait_state(RUNNING, START_S)

    def wait_state(self, state: int, timeout: float, pred=lambda v: True) -> dict:
        hb = self.node.wait_for("CTRL_HEARTBEAT", timeout, pred=lambda v: v["state"] == state and pred(v),
                                lag=TAP_LAG_S)
        assert hb is not None, self.log(self.daemon)
        return hb

    @staticmethod
    def log(p) -> str:
        return open(p.log_path).read()[-4000:] if p is not None else ""

    def ensure_running(self) -> None:
        """Each test starts from RUNNING on a healthy sensor: one that failed must not take
        the next with it (a fault test that failed left its fault growing on the drive:
        an incipient offset past loop.max_speed_rpm latched the next test's stack on
        implausible samples). Judged on the heartbeats sent from now on: the tap's queue
        holds the frames of the last tool's run, and a RUNNING heartbeat from before a
        stop there let a test inject into a stopped stack (a fresh-clone CI run)."""
        self.node.drain()
        if self.node.wait_for("CTRL_HEARTBEAT", 1.0, pred=lambda v: v["state"] == RUNNING and v["mode"] == 0) is None:
            self.clear_fault()
            self.clear_all()
            self.wait_state(RUNNING, 30.0)

    def clear_fault(self) -> None:
        """FAULT_INJECT clear from the test's node (the frames `smofc inject clear` sends)."""
        for m in multiframe(Codec(), "FAULT_INJECT", 0, {"kind": 0, "delay": 0.0}, []):
            self.node.bus.send(m)

    def clear_all(self) -> None:
        """CTRL_COMMAND CLEAR to all, from the test's node (as any CAN tool builds it from
        the DBC): `smofc clear` itself runs once, in the ESTOP test; a tool's start costs
        ~20 s in the guest."""
        self.node.send("CTRL_COMMAND", command=1, target=0)

    def listen(self, seconds: float) -> None:
        self.node.clear()
        self.node.pump(time.monotonic() + seconds)

    def close(self):
        self.node.close()
        self.procs.stop_all()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    require_vcan0()
    keep = os.environ.get("SMOFC_VM_OUT")  # the guest's run directory: the logs outlive the guest
    tmp = Path(keep) / "socketcan" if keep else tmp_path_factory.mktemp("socketcan")
    tmp.mkdir(parents=True, exist_ok=True)
    s = Stack(tmp)
    try:
        s.start_drive()
        s.start_daemon()
        yield s
    finally:
        s.close()


def test_identify_is_refused_while_the_daemon_is_the_sync_master(stack):
    r = tool("identify", "--config", stack.daemon_cfg, "--out", str(stack.tmp / "ident-refused"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "another SYNC master is on the bus" in lines[-1], r.stderr[-2000:]
    assert not (stack.tmp / "ident-refused").exists()


def test_the_drive_answers_every_sync_and_the_stack_holds_100_rpm(stack):
    stack.ensure_running()
    # past the 2 s ramp and the robust default's 3 s commissioning window
    stack.listen(5.0)
    # 5 s of the stack, then the answers of its last SYNCs (a guest's worst stall: 0.93 s)
    t_end = stack.node.window(5.0, settle=1.5)
    seen = stack.node.seen
    syncs = {v["counter"] for t, v in seen["SYNC"] if t < t_end}
    enc = {v["counter"] for _, v in seen["DRIVE_ENCODER"]}
    cmds = {v["counter"] for _, v in seen["VOLTAGE_CMD"]}
    # natively the loop holds its period; in the guest the rate is the emulator's (one run
    # heard 157 of 250: overruns skip cycles) and the test is of function: enough SYNCs to
    # judge on
    assert len(syncs) >= (100 if GUEST else 0.9 * 5.0 / PERIOD), len(syncs)
    # The tap heard every frame on the bus (a 16 MiB buffer, and the kernel counts what it
    # dropped): what it did not hear was not sent. Every SYNC was answered by the drive and
    # commanded by the controller (the defect: 0 of 1,745 answered on vcan0).
    assert stack.node.window_dropped == 0, stack.node.window_dropped
    assert syncs <= enc and syncs <= cmds, (len(syncs), sorted(syncs - enc), sorted(syncs - cmds))
    truth = [v["speed_true"] for _, v in seen["DRIVE_TRUTH"]]
    # held: on average at the reference (the simulator's mean error is under 0.1 rpm at
    # either period), and every sample within TRACK_BOUND_RPM
    mean = sum(truth) / len(truth)
    assert abs(mean - 100.0) < 1.0 and all(abs(w - 100.0) < TRACK_BOUND_RPM for w in truth), (
        mean, min(truth), max(truth))
    assert all(v["state"] == RUNNING for _, v in seen["CTRL_HEARTBEAT"])
    r = tool("status")
    assert r.returncode == 0 and "controller: RUNNING" in r.stdout and "w_ref 100.00" in r.stdout, r.stdout + r.stderr


def test_an_abrupt_fault_injected_over_socketcan_switches_to_the_estimate_and_tracking_holds(stack):
    stack.ensure_running()
    r = tool("inject", "abrupt")
    assert r.returncode == 0, r.stderr
    assert _held_on_the_estimate(stack, 0.5, 10.0), "no switch to the estimate"
    stack.listen(3.0)
    truth = [v["speed_true"] for _, v in stack.node.seen["DRIVE_TRUTH"]]
    modes = {v["mode"] for _, v in stack.node.seen["CTRL_STATUS"]}
    # on the estimate the true speed stays near the reference (ABRUPT_BOUND_RPM); never SAFE_STOP
    mean = sum(truth) / len(truth) if truth else float("nan")
    assert truth and all(abs(w - 100.0) < ABRUPT_BOUND_RPM for w in truth) and abs(mean - 100.0) < ABRUPT_MEAN_RPM, (
        min(truth), max(truth), mean, _command_latency_us(stack.node))
    assert modes == {1}, modes
    r = tool("inject", "clear")
    assert r.returncode == 0, r.stderr
    # the sensor is back: re-admitted (the default does not latch)
    assert stack.node.wait_for("CTRL_STATUS", 20.0, pred=lambda v: v["mode"] == 0) is not None


def _command_latency_us(node) -> float:
    """SYNC -> VOLTAGE_CMD of the same counter on the bus (the kernel's receive stamps
    of the tap's frames), the median, us."""
    sync = {v["counter"]: t for (_, v), t in zip(node.seen["SYNC"], node.stamps["SYNC"])}
    d = sorted(t - sync[v["counter"]] for (_, v), t in zip(node.seen["VOLTAGE_CMD"], node.stamps["VOLTAGE_CMD"])
               if v["counter"] in sync)
    assert d, "no SYNC and VOLTAGE_CMD of one counter seen"
    return d[len(d) // 2] * 1e6


def _held_on_the_estimate(stack, seconds: float, timeout: float) -> bool:
    """Mode ESTIMATED without a break for ``seconds``, within ``timeout``: a detection that
    holds. (In the guest, timing noise raises short false alarms that are
    re-admitted within 0.5 s; a growing fault keeps the feedback on the estimate.)"""
    t_end = time.monotonic() + timeout
    since = None
    while time.monotonic() < t_end:
        st = stack.node.wait_for("CTRL_STATUS", 1.0)
        if st is None:
            continue
        if st["mode"] == 1:
            since = since or time.monotonic()
            if time.monotonic() - since >= seconds:
                return True
        else:
            since = None
    return False


def test_an_incipient_fault_injected_over_socketcan_is_detected(stack):
    stack.ensure_running()
    stack.listen(2.0)
    r = tool("inject", "incipient", "--slope", INCIPIENT_SLOPE, "--u", "5")
    assert r.returncode == 0, r.stderr
    # the robust default detects this one in ~1.6 s (the robustness report); 30 s is the
    # offset's growth to well past the threshold, far past any detector's delay
    assert _held_on_the_estimate(stack, 2.0, 30.0), "incipient fault not detected (or not held)"
    assert tool("inject", "clear").returncode == 0
    assert stack.node.wait_for("CTRL_STATUS", 30.0, pred=lambda v: v["mode"] == 0) is not None


def test_estop_and_clear_over_socketcan(stack):
    stack.ensure_running()
    r = tool("estop")  # --target all: the controller and the drive
    assert r.returncode == 0, r.stderr
    hb = stack.wait_state(SAFE_STOP, 5.0)
    assert stack.node.wait_for("DRIVE_HEARTBEAT", 5.0, pred=lambda v: v["state"] == DRIVE_ESTOP) is not None
    # the ESTOP stopped the controller; the drive's own ESTOP latch, heard within the
    # same heartbeat period, is then what the controller names (a drive that latched
    # itself needs an operator whatever stopped us first): estop, then drive_latched
    assert hb["reason"] in (4, 5), hb
    assert wait_for(lambda: "SAFE_STOP: estop" in stack.log(stack.daemon), 10.0, step=0.2), stack.log(stack.daemon)
    r = tool("clear", "--target", "all")
    assert r.returncode == 0, r.stderr
    stack.wait_state(RUNNING, 20.0)


def _decoded_names(log_text: str) -> str:
    """``cantools decode --single-line imdu.dbc < log``, run in this process: the same
    log reader and formatter (cantools/subparsers/decode.py) without a process start:
    the command (Python, cantools, the DBC, 1.5 s of frames) ran past 120 s in a guest
    on a loaded host, beside the stack at SCHED_FIFO."""
    import io

    from cantools import database, logreader
    from cantools.subparsers.__utils__ import format_message_by_frame_id

    db = database.load_file(str(ROOT / "smofc_protocol" / "imdu.dbc"))
    out = []
    for line, frame in logreader.Parser(io.StringIO(log_text)).iterlines(keep_unknowns=True):
        if frame is not None:
            line += " ::" + format_message_by_frame_id(db, frame.frame_id, frame.data, True, True, True,
                                                       allow_truncated=False, allow_excess=False)
        out.append(line)
    return "\n".join(out)


def test_candump_and_the_python_can_logger_record_the_stack_and_cantools_decodes_both(stack):
    stack.ensure_running()
    out = stack.tmp
    logger = subprocess.Popen([str(ROOT / ".venv" / "bin" / "python"), "-m", "can.logger", "-i", CAN["interface"],
                               "-c", CAN["channel"], "-f", str(out / "can-logger.log")], stdout=subprocess.DEVNULL,
                              stderr=subprocess.STDOUT)
    stack.procs.procs.append(logger)
    # the logger is up once it writes; then candump (C: up at once) joins and both record
    # the same stretch
    deadline = time.monotonic() + START_S
    while time.monotonic() < deadline and (not (out / "can-logger.log").exists()
                                           or (out / "can-logger.log").stat().st_size == 0):
        time.sleep(0.2)
    dump = subprocess.Popen(["candump", "-L", CAN["channel"]], stdout=open(out / "candump.log", "w"),
                            stderr=subprocess.STDOUT)
    stack.procs.procs.append(dump)
    time.sleep(3.0)
    stack.procs.stop(logger, signal.SIGINT)
    stack.procs.stop(dump, signal.SIGINT)
    texts = {"candump": (out / "candump.log").read_text(), "can.logger": (out / "can-logger.log").read_text()}
    # decoded: 1.5 s both recorded, from candump's first frame (the same kernel stamps,
    # CLOCK_REALTIME): every frame of the stack is in it (the 10 Hz heartbeats 15 times).
    # The logger's file fills only after its buffer: it held ~30 s of the guest's bus by
    # then, and cantools took minutes to decode it there; 3 s of both took over 120 s in a
    # guest on a loaded host
    first = float(re.match(r"\((\d+\.\d+)\)", texts["candump"]).group(1))
    for who, text in texts.items():
        texts[who] = "".join(ln for ln in text.splitlines(keepends=True)
                             if (m := re.match(r"\((\d+\.\d+)\)", ln)) and first <= float(m.group(1)) <= first + 1.5)
    counters = {}
    for who, text in texts.items():
        decoded = _decoded_names(text)
        # node 1's messages by their names in the DBC of N nodes (NAME_N1); SYNC is everyone's
        for name in ("SYNC", "DRIVE_ENCODER_N1", "DRIVE_CURRENT_N1", "VOLTAGE_CMD_N1", "CTRL_STATUS_N1",
                     "DRIVE_HEARTBEAT_N1"):
            assert f"{name}(" in decoded, (who, name, decoded[:500])
        # a line: "(stamp) vcan0 080#...  :: SYNC(counter: 1234)"
        counters[who] = set(re.findall(r"SYNC\(counter: (\d+)\)", decoded))
    # the two tools read the same bus: the SYNCs of the stretch they both recorded agree
    both = counters["candump"] & counters["can.logger"]
    assert len(both) >= 0.5 * min(len(c) for c in counters.values()) > 0, {k: len(v) for k, v in counters.items()}


def test_a_lost_link_is_a_safe_stop_named_bus_lost_and_clear_restarts(stack):
    stack.ensure_running()
    subprocess.run(["ip", "link", "set", CAN["channel"], "down"], check=True)
    time.sleep(1.0)
    subprocess.run(["ip", "link", "set", CAN["channel"], "up"], check=True)
    hb = stack.wait_state(SAFE_STOP, 5.0)
    assert hb["reason"] == 8, hb  # bus_lost, not samples_missing: the daemon knew why
    assert "CAN bus: link down (ENETDOWN)" in stack.log(stack.daemon)
    stack.clear_all()
    stack.wait_state(RUNNING, 20.0)


def test_bus_off_reported_by_the_controller_stops_and_its_restart_allows_a_clear(stack):
    stack.ensure_running()
    import can

    with can.Bus(interface=CAN["interface"], channel=CAN["channel"]) as bus:
        # what a CAN controller's driver reports (linux/can/error.h): bus-off, then restarted
        bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False, data=bytes(8)))
        hb = stack.wait_state(SAFE_STOP, 5.0)
        assert hb["reason"] == 8, hb
        stack.clear_all()
        # refused: still bus-off
        assert stack.node.wait_for("CTRL_HEARTBEAT", 3.0, pred=lambda v: v["state"] == RUNNING) is None
        bus.send(can.Message(arbitration_id=0x100, is_error_frame=True, is_extended_id=False, data=bytes(8)))
    # the clear is judged on what the daemon has read since: good samples and the drive's
    # heartbeat (10 Hz). A CLEAR sent at once after the restart was refused in the guest
    # (cause still present), rightly; then one the daemon's heartbeat has followed
    stack.node.clear()
    assert stack.node.wait_for("DRIVE_HEARTBEAT", 5.0) is not None
    assert stack.node.wait_for("CTRL_HEARTBEAT", 5.0) is not None
    stack.clear_all()
    stack.wait_state(RUNNING, 20.0)


def test_the_daemon_killed_leaves_the_drive_at_0_v_latched(stack):
    stack.ensure_running()
    stack.procs.stop(stack.daemon, signal.SIGKILL)
    hb = stack.node.wait_for("DRIVE_HEARTBEAT", 5.0, pred=lambda v: v["state"] == DRIVE_WATCHDOG)
    assert hb is not None, "the drive did not latch its watchdog"
    stack.listen(1.0)
    states = {v["state"] for _, v in stack.node.seen["DRIVE_HEARTBEAT"]}
    assert states == {DRIVE_WATCHDOG}, states  # latched: no controller, no voltage
    # a new controller acknowledges the latch (enable 0) and starts again; this one also
    # records for Rerun, whose telemetry process taps DRIVE_TRUTH on the same bus
    stack.start_daemon("--rerun", f"save={stack.tmp / 'run.rrd'}")
    # the telemetry process says so once its tap is on the bus (importing Rerun takes it
    # ~70 s in the guest; the loop's samples wait in the ring, the bus's frames do not)
    assert wait_for(lambda: "telemetry: save=" in stack.log(stack.daemon), START_S, step=0.5), stack.log(stack.daemon)
    stack.listen(3.0)


def test_the_drive_killed_is_a_safe_stop_at_0_v(stack):
    stack.ensure_running()
    stack.listen(1.0)
    stack.procs.stop(stack.drive, signal.SIGKILL)
    hb = stack.wait_state(SAFE_STOP, 5.0)
    assert hb["reason"] in (1, 2), hb  # drive_heartbeat_lost or samples_missing: whichever comes first
    stack.listen(1.0)
    cmds = [v for _, v in stack.node.seen["VOLTAGE_CMD"]]
    assert cmds and all(v["enable"] == 0 and v["voltage"] == 0.0 for v in cmds)


def test_identify_as_the_sync_master_over_socketcan_ends_with_its_reason_at_0_v(stack):
    """identify's own loop on vcan0 (a full commissioning needs the 2 ms period the guest
    cannot hold: the L steps are 10 ms long at L/R = 10 ms): a current limit too low to
    measure R is refused after the first holds, one line, exit 1, last command 0 V."""
    stack.procs.stop(stack.daemon)
    stack.start_drive()
    stack.node.clear()
    # 10 good samples in a row to start on, as the local-bus identify tests: a guest on a
    # loaded host did not see 50 in a row within identify's 3 s wait for the drive
    cfg = yaml.safe_load(Path(stack.daemon_cfg).read_text())
    cfg["loop"]["start_ticks"] = 10
    cfg_path = stack.tmp / "identify.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    p = stack.procs.start(SMOFC + ["identify", "--config", str(cfg_path), "--out", str(stack.tmp / "ident"),
                                   "--max-current", "0.05"], name="identify")
    deadline = time.monotonic() + TOOL_S + 60
    while p.poll() is None and time.monotonic() < deadline:
        stack.node.pump(time.monotonic() + 0.2)
    stack.node.pump(time.monotonic() + 0.5)
    log = open(p.log_path).read()
    lines = [ln for ln in log.strip().splitlines() if "error" in ln]
    assert p.returncode == 1 and len(lines) == 1 and "--max-current 0.05 A is too low" in lines[0], log[-2000:]
    cmds = [v for _, v in stack.node.seen["VOLTAGE_CMD"]]
    assert len(cmds) > 10 and cmds[-1]["voltage"] == 0.0 and cmds[-1]["enable"] == 0
    assert max(abs(v["current"]) for _, v in stack.node.seen["DRIVE_CURRENT"]) <= 0.05


def test_the_recording_holds_the_true_speed_its_tap_read_over_socketcan(stack):
    """The daemon started after the kill recorded for Rerun (--rerun save=); its telemetry
    process read DRIVE_TRUTH on vcan0 itself (the loop does not carry it)."""
    from tests.support.rrd import read_rrd

    rows, _ = read_rrd(stack.tmp / "run.rrd")
    assert rows.get("/speed/true", 0) > 0 and rows.get("/speed/measured", 0) > 0, rows


def test_a_tap_that_cannot_keep_up_counts_every_frame_the_kernel_dropped():
    """The count the taps above rely on: with a receive buffer of a few frames and nobody
    reading, what was sent is what was heard plus what the kernel says it dropped."""
    import can

    from smofc_common.frameio import FrameIO

    require_vcan0()
    # an extended ID: no node of the stack reads one (their kernel filters are their own
    # standard IDs), and the tap's filter lets nothing of the stack's through
    probe = 0x1ABC0DE
    tap = can.Bus(interface=CAN["interface"], channel=CAN["channel"],
                  can_filters=[{"can_id": probe, "can_mask": 0x1FFFFFFF, "extended": True}])
    sender = can.Bus(interface=CAN["interface"], channel=CAN["channel"])
    try:
        io = FrameIO(tap, rcvbuf=4096)  # the kernel's floor: a handful of frames
        sent = 100  # within the sender's own send buffer: none refused there
        for i in range(sent):
            sender.send(can.Message(arbitration_id=probe, data=i.to_bytes(2, "little"), is_extended_id=True))
        heard = []
        while (fr := io.recv(0.5)) is not None:
            heard.append(int.from_bytes(fr[3], "little"))
        # the count rides on the next frame queued after the drops: one more, read at once
        sender.send(can.Message(arbitration_id=probe, data=sent.to_bytes(2, "little"), is_extended_id=True))
        fr = io.recv(5.0)
        assert fr is not None and int.from_bytes(fr[3], "little") == sent
        assert io.socketcan is not None and io.socketcan.rx_drops_known
        dropped = io.counters()["rx_dropped"]
        assert 0 < len(heard) < sent and len(heard) + dropped == sent, (len(heard), dropped)
        assert heard == sorted(heard)  # what was kept arrived in order
    finally:
        tap.shutdown()
        sender.shutdown()
