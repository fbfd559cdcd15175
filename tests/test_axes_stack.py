"""Three axes as real processes on the local bus: three `smofc drive --node N`, one `smofc run`
with configs/axes3.yaml, the test as a tap and a tool. A fault on node 2 stays node 2's;
a killed drive stops its axis, or every axis with stop_together; every axis's answers are
counted against its SYNCs; a bus log of the three decodes in cantools with the kept DBC."""

from __future__ import annotations

import json
import signal
import time

import can
import cantools
import pytest

from smofc_common.config import load_yaml
from smofc_protocol.addressing import DBC_PATH
from tests.support.bus_node import BusNode
from tests.support.common import ROOT, run_cli
from tests.support.stack import RUNNING, SAFE_STOP, start_daemon, start_drive

NODES = (1, 2, 3)
#: what the tap reads (of every node): the stack's other frames it does not look at, a
#: third of them (every drive's DRIVE_CURRENT, the daemon's CTRL_SIGNALS)
TAPPED = ("SYNC", "VOLTAGE_CMD", "DRIVE_ENCODER", "CTRL_STATUS", "CTRL_HEARTBEAT")
#: past the 3 s ramp of axis 3 and the default's 3 s commissioning window (rls.commissioning_s)
SETTLED_S = 4.0


def _stack(procs, tmp_path, channel, stop_together: bool, telemetry: dict | None = None):
    drives = {}
    # the tap reads through the loops' own frame path (raw: no can.Message per frame): it
    # must keep up with the stack's 6,500 frames/s beside its real-time processes, or the
    # senders drop what it did not read (the daemon's bus.tx_dropped, asserted 0 below)
    tap = BusNode(channel, raw=True, listen=NODES, names=TAPPED)
    for n in NODES:
        # no DRIVE_TRUTH: a third fewer frames for the tap to read on two cores
        p, t = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1, "send_truth": False}},
                           name=f"drive{n}", node_id=n, listen=NODES)
        drives[n] = p
        t.close()
    cfg = load_yaml(ROOT / "configs/axes3.yaml")
    cfg["loop"] = {"stop_together": stop_together}
    if telemetry:
        cfg["telemetry"] = telemetry
    stats = tmp_path / "daemon-stats.json"
    daemon = start_daemon(procs, tmp_path, channel, {k: v for k, v in cfg.items() if k != "can"},
                          args=["--stats-json", str(stats)])
    missing = tap.wait_all("CTRL_HEARTBEAT", NODES, 20.0, pred=lambda v: v["state"] == RUNNING)
    assert not missing, (missing, open(daemon.log_path).read()[-3000:])
    return drives, daemon, tap, stats


def _states(tap, seconds: float) -> dict[int, dict]:
    tap.clear()
    tap.pump(time.monotonic() + seconds)
    return {n: tap.by_node[("CTRL_HEARTBEAT", n)][-1][1] for n in NODES}


def test_a_fault_on_node_2_stays_node_2_s_and_a_killed_drive_stops_only_its_axis(bus_env, channel, procs, tmp_path):
    drives, daemon, tap, stats = _stack(procs, tmp_path, channel, stop_together=False)
    with tap:
        tap.pump(time.monotonic() + SETTLED_S)
        tap.clear()
        r = run_cli(["inject", "abrupt", "--node", "2", "--can-channel", channel, "--no-confirm"], tap=tap)
        assert r.returncode == 0, r.stderr
        tap.pump(time.monotonic() + 2.0)
        syncs = [v["counter"] for _, v in tap.seen["SYNC"]]
        pos = {c: i for i, c in enumerate(syncs)}
        # each axis's commands against its SYNCs, judged below once the daemon's count of
        # frames its receivers lost says the tap heard everything
        cmds = {n: {v["counter"] for _, v in tap.by_node[("VOLTAGE_CMD", n)]} for n in NODES}
        answered = {n: sum(1 for c in syncs if c in cmds[n]) for n in NODES}
        for n in NODES:
            modes = {v["mode"] for _, v in tap.by_node[("CTRL_STATUS", n)]}
            assert modes == ({0, 1} if n == 2 else {0}), (n, modes)  # only node 2 ever switches
        enc2 = [(v["counter"], v["speed_meas"]) for _, v in tap.by_node[("DRIVE_ENCODER", 2)] if v["counter"] in pos]
        first_bad = next(pos[c] for c, w in enc2 if w == 0.0)
        switch = next(pos[v["counter"]] for _, v in tap.by_node[("CTRL_STATUS", 2)]
                      if v["mode"] == 1 and v["counter"] in pos)
        assert 0 <= switch - first_bad <= 2, (first_bad, switch)  # within 2 samples

        r = run_cli(["status", "--json", "--can-channel", channel], tap=tap)
        ax = {a["node"]: a for a in json.loads(r.stdout)["axes"]}
        assert r.returncode == 0 and sorted(ax) == list(NODES), r.stdout
        assert [ax[n]["mode"] for n in NODES] == ["SENSOR", "ESTIMATED", "SENSOR"]
        assert ax[2]["w_ref_rpm"] == pytest.approx(200.0) and ax[3]["w_ref_rpm"] == pytest.approx(-150.0)

        procs.stop(drives[3], sig=signal.SIGKILL)
        st = _states(tap, 1.5)
        assert st[3]["state"] == SAFE_STOP and st[1]["state"] == RUNNING and st[2]["state"] == RUNNING, st
    procs.stop(daemon)
    s = json.loads(stats.read_text())
    by = {a["node"]: a for a in s["axes"]}
    assert [by[n]["counters"]["syncs"] for n in NODES] == [s["ticks"]] * 3
    # no receiver's queue was ever full, the tap's included (the local bus counts what a
    # slow reader lost at its sender): what the tap did not hear was not sent
    assert s["bus"]["tx_dropped"] == 0, s["bus"]
    # each axis's command answered its SYNCs (the 99.9 %, per axis)
    assert all(answered[n] >= 0.999 * len(syncs) for n in NODES), (answered, len(syncs))
    # no answer of one axis counted as another's: each axis decoded at most one answer of each
    # kind per SYNC, never two for one (duplicate_answers), and a stale one (late: its
    # counter an earlier SYNC's) only for a tick that axis missed
    for n in NODES:
        c, dec = by[n]["counters"], by[n]["decoded"]
        assert c["duplicate_answers"] == 0 and c["stale_frames"] <= 2 * c["missed_samples"], (n, c)
        assert dec["DRIVE_ENCODER"] <= s["ticks"] and dec["DRIVE_CURRENT"] <= s["ticks"], (n, dec)
    assert by[1]["counters"]["detections"] == by[3]["counters"]["detections"] == 0
    assert by[2]["counters"]["detections"] == 1
    assert not any(s["other_frames"].values()), s["other_frames"]


def test_with_stop_together_a_killed_drive_stops_every_axis(bus_env, channel, procs, tmp_path):
    rrd = tmp_path / "axes.rrd"
    drives, daemon, tap, stats = _stack(procs, tmp_path, channel, stop_together=True,
                                        telemetry={"rerun": f"save={rrd}"})
    log = tmp_path / "axes.log"
    rec_bus = can.Bus(interface="localbus", channel=channel)
    logger = can.Logger(str(log))
    notifier = can.Notifier(rec_bus, [logger])
    with tap:
        tap.pump(time.monotonic() + 1.0)
        notifier.stop()
        logger.stop()
        rec_bus.shutdown()
        procs.stop(drives[3], sig=signal.SIGKILL)
        st = _states(tap, 1.5)
        assert all(st[n]["state"] == SAFE_STOP for n in NODES), st
        reasons = {n: tap.codec.choices("CTRL_HEARTBEAT", "reason")[st[n]["reason"]] for n in NODES}
        assert reasons == {1: "axis_stopped", 2: "axis_stopped", 3: "samples_missing"}, reasons
        # in the same tick: the last enabled command of every axis has one counter
        last_on = {n: max(v["counter"] for _, v in tap.by_node[("VOLTAGE_CMD", n)] if v["enable"]) for n in NODES}
        assert len(set(last_on.values())) == 1, last_on
    procs.stop(daemon)
    # the bus log of the three axes, decoded by cantools with the kept DBC (nodes 1..8)
    db = cantools.database.load_file(str(DBC_PATH))
    names: dict[str, int] = {}
    for msg in can.LogReader(str(log)):
        m = db.get_message_by_frame_id(msg.arbitration_id)
        m.decode(msg.data)
        names[m.name] = names.get(m.name, 0) + 1
    for n in NODES:
        for base in ("VOLTAGE_CMD", "DRIVE_ENCODER", "DRIVE_CURRENT", "CTRL_STATUS"):
            assert names.get(f"{base}_N{n}", 0) > 200, (base, n, names)  # 1 s at 500 Hz
    assert names["SYNC"] > 400
    # the recording: each axis's signals under axis<node>/, a record per axis and tick, and
    # each axis's SAFE_STOP in its own events
    time.sleep(1.0)  # the telemetry process writes its last batch after the loop closes the ring
    from tests.support.rrd import read_rrd

    rows, _t = read_rrd(rrd)
    s = json.loads(stats.read_text())
    ticks, skipped = s["ticks"], s["timing"]["missed_cycles"]  # a skipped cycle has its row too
    for n in NODES:
        assert 0.9 * ticks <= rows[f"/axis{n}/speed/measured"] <= ticks + skipped, (n, rows, ticks, skipped)
        assert rows[f"/axis{n}/events"] >= 2, n  # RUNNING, then its SAFE_STOP
    assert "/speed/measured" not in rows  # no single-axis paths beside them
