"""Three axes on SocketCAN (vcan0): three `smofc drive --node N` and one `smofc run` with
configs/axes3.yaml's axes, the can: section swapped for configs/can-socketcan.yaml's, in the
guest where this kernel has no vcan (scripts/test.sh). Each program's kernel filters are its
own node's IDs; a fault injected on node 2 switches node 2 only; node 3's drive killed stops
every axis (stop_together, the default).

In the guest the stack runs at 2.5 times tests/test_socketcan.py's guest period, 50 ms, with
what scales with it: three drives and the loop there are four Python processes on two
emulated CPUs, and they use both whole (measured over 3.6 s: 6.2 s of CPU for the three
drives, and a normal-priority process beside them waited 1-4 s for a 0.1 s sleep). Every
5-10 s the drives there answered nothing for 1.1-1.7 s (their SYNC read latency's maximum:
vcan's deliveries waiting in ksoftirqd, a normal-priority thread, behind the SCHED_FIFO
stack; the guest now runs it at SCHED_FIFO 90, scripts/vm/guest-rt.sh, and the longest read
was 66-273 ms in three runs), past the 25 missing samples (1.25 s) of the guest's timing,
and the axes stopped on samples_missing in two runs of three; here the loop stops after 50
(2.5 s), past the longest stall measured. After such a stall the healthy axes' residuals
reached 10.6-12.1 rpm (a CI run: two axes at once, as the stall began, and one 2 s later),
past the guest's allowance of 5 rpm (GUEST_FDI), and they switched to their estimates; here
the allowance is 15 rpm and the threshold 30 rpm (STALL_FDI), past those transients, while
node 2's abrupt fault (a residual of 175-191 rpm) is still detected at once (instant_factor:
4 thresholds, 128 rpm), and a fault that reached another node's drive would be too. The test
is of function: the addressing over SocketCAN, not the loop's timing or the detector's
margins."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
import yaml

from smofc_common.config import deep_merge
from smofc_protocol.protocol import EVERY_NODE, Codec, multiframe
from tests.support.bus_node import BusNode
from tests.support.common import GUEST, ROOT, SMOFC, START_S, Procs, require_vcan0
from tests.support.guest import GUEST_TIMING

pytestmark = pytest.mark.vcan

CAN = yaml.safe_load((ROOT / "configs" / "can-socketcan.yaml").read_text())["can"]
NODES = (1, 2, 3)
RUNNING, SAFE_STOP = 2, 3
SCALE = 2.5  # of the guest's timing (module docstring)
LAG_S = 2.0  #: how long after a SYNC its answers may still come, s (the worst measured in the guest: 1.7 s at 50 ms)
#: the detector past the guest's stall transients (module docstring)
STALL_FDI = {"threshold_rpm": 30.0, "cusum_drift_rpm": 15.0, "fast_drift_rpm": 40.0}


def _scaled(role: str) -> dict:
    t = GUEST_TIMING[role]
    if role == "drive":
        return deep_merge(t, {"drive": {"cmd_timeout_s": t["drive"]["cmd_timeout_s"] * SCALE,
                                        "presync_us": t["drive"]["presync_us"] * SCALE,
                                        "idle_step_us": t["drive"]["idle_step_us"] * SCALE, "send_truth": False}})
    lp = t["loop"]
    return deep_merge(t, {"core": {"period_s": t["core"]["period_s"] * SCALE, "fdi": STALL_FDI},
                          # room for the guest's stalls (module docstring): 50 samples, 2.5 s
                          "loop": {"collect_window_s": lp["collect_window_s"] * SCALE, "missing_limit": 50,
                                   "drive_heartbeat_timeout_s": lp["drive_heartbeat_timeout_s"] * SCALE}})


def _config(tmp: Path, shipped: str, role: str) -> str:
    data = yaml.safe_load((ROOT / "configs" / shipped).read_text())
    data["can"] = dict(CAN)
    if GUEST:
        data = deep_merge(data, _scaled(role))
    path = tmp / f"axes-{shipped}"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_three_axes_over_socketcan_keep_to_their_node_ids(tmp_path):
    require_vcan0()
    keep = os.environ.get("SMOFC_VM_OUT")  # the guest's run directory: the logs outlive the guest
    tmp = Path(keep) / "socketcan-axes" if keep else tmp_path
    tmp.mkdir(parents=True, exist_ok=True)
    procs = Procs(tmp)
    tap = BusNode(CAN["channel"], interface=CAN["interface"], raw=True, listen=NODES)
    try:
        drive_cfg = _config(tmp, "drive.yaml", "drive")
        # all four at once: a start is ~1 min of imports in the guest, and the loop waits in
        # WAIT_DRIVE for drives that are not up yet
        drives = {n: procs.start(SMOFC + ["drive", "--config", drive_cfg, "--node", str(n)], name=f"drive{n}")
                  for n in NODES}
        daemon = procs.start(SMOFC + ["run", "--config", _config(tmp, "axes3.yaml", "daemon")], name="daemon")
        missing = tap.wait_all("CTRL_HEARTBEAT", NODES, START_S, pred=lambda v: v["state"] == RUNNING)
        assert not missing, (missing, open(daemon.log_path).read()[-3000:],
                             [open(p.log_path).read()[-1000:] for p in drives.values()])
        # 4 s of the stack, then the answers of its last SYNCs (a drive's read latency in the
        # guest: LAG_S)
        t_end = tap.window(4.0, settle=LAG_S)
        syncs = {v["counter"] for t, v in tap.seen["SYNC"] if t < t_end}
        assert len(syncs) > 20, len(syncs)
        # the tap heard every frame on the bus (its buffer holds 40 s of them, and the kernel
        # counts what it dropped): what it did not hear was not sent
        assert tap.window_dropped == 0, tap.window_dropped
        for n in NODES:
            cmds = {v["counter"] for _, v in tap.by_node[("VOLTAGE_CMD", n)]}
            enc = {v["counter"] for _, v in tap.by_node[("DRIVE_ENCODER", n)]}
            # each drive answered every SYNC (it answers each one it reads) and each axis
            # commanded it (every tick sends every axis's command)
            assert syncs <= enc and syncs <= cmds, (n, len(syncs), sorted(syncs - enc), sorted(syncs - cmds))
        # an abrupt fault on node 2: the frames `smofc inject abrupt --node 2` sends (a tool's
        # start costs ~20 s in the guest)
        for m in multiframe(Codec(node=2), "FAULT_INJECT", 1, {"kind": 1, "delay": 0.0}, []):
            tap.bus.send(m)
        assert tap.wait_all("CTRL_STATUS", (2,), 20.0, pred=lambda v: v["mode"] == 1) == set()
        tap.clear()
        tap.pump(time.monotonic() + 2.0)
        modes = {n: {v["mode"] for _, v in tap.by_node[("CTRL_STATUS", n)]} for n in NODES}
        assert modes == {1: {0}, 2: {1}, 3: {0}}, (modes, open(daemon.log_path).read()[-3000:],
                                                   [open(p.log_path).read()[-1000:] for p in drives.values()])
        # node 3's drive silenced: every axis stops (stop_together), the others naming
        # axis_stopped. In the guest it is frozen (SIGSTOP), not killed: a process torn down
        # there stalls the guest's other processes (measured: the other drives' SYNC read
        # latency reached 0.93 s at a SIGKILL, every axis lost its samples at once and
        # stopped on samples_missing). The local-bus test kills it (tests/test_axes_stack.py).
        if GUEST:
            os.kill(drives[3].pid, signal.SIGSTOP)  # continued and stopped with the rest at the end
        else:
            procs.stop(drives[3], signal.SIGKILL)
        reasons = Codec(listen=EVERY_NODE).choices("CTRL_HEARTBEAT", "reason")
        assert not tap.wait_all("CTRL_HEARTBEAT", NODES, 30.0, pred=lambda v: v["state"] == SAFE_STOP)
        last = {n: tap.by_node[("CTRL_HEARTBEAT", n)][-1][1] for n in NODES}
        assert {n: reasons[v["reason"]] for n, v in last.items() if n != 3} == {1: "axis_stopped",
                                                                                2: "axis_stopped"}, last
    finally:
        tap.close()
        procs.stop_all()
