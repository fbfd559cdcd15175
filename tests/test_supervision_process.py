"""Supervision over the bus with the shipped configs: the wiring of the rules that
tests/test_controller_node.py checks to the tick (real processes, the test as a tool)."""

from __future__ import annotations

import os
import signal
import time

import yaml

from smofc_common.config import deep_merge
from tests.support.common import ROOT, SMOFC, run_cli, write_config
from tests.support.bus_node import BusNode
from tests.support.stack import SAFE_STOP, wait_running

DISABLED, ENABLED, WATCHDOG = 0, 1, 2
R_ESTOP = 4


def _shipped(name: str, channel: str, extra: dict | None = None) -> dict:
    """A shipped config on this test's channel, with ``extra`` merged in."""
    cfg = yaml.safe_load((ROOT / "configs" / name).read_text())
    return deep_merge(cfg, {"can": {"interface": "localbus", "channel": channel}, **(extra or {})})


def _start(procs, tmp_path, channel, daemon_loop=None):
    """The shipped drive.yaml and default.yaml (missing_limit 10, cmd_timeout_s 20 ms), on this
    test's channel, with ``daemon_loop`` keys changed."""
    dcfg = _shipped("drive.yaml", channel)
    assert dcfg["drive"]["cmd_timeout_s"] == 0.02
    node = BusNode(channel)
    drive = procs.start(SMOFC + ["drive", "--config", str(write_config(tmp_path, "drive.yaml", dcfg))], name="drive")
    assert node.wait_for("DRIVE_HEARTBEAT", 15.0) is not None
    ccfg = _shipped("default.yaml", channel, {"loop": daemon_loop} if daemon_loop else None)
    daemon = procs.start(SMOFC + ["run", "--config", str(write_config(tmp_path, "daemon.yaml", ccfg))], name="daemon")
    wait_running(node, daemon)
    return node, drive, daemon


def test_shipped_defaults_an_estop_holds_under_auto_recover_a_clear_restarts_and_sigterm_leaves_the_drive_disabled(
        bus_env, channel, procs, tmp_path):
    """A log once seen, over the bus: with auto_recover (as the soak runs) an ESTOP lasted one
    tick. Now it holds until the one CLEAR, the restart takes no detection, and SIGTERM
    leaves the drive DISABLED (it took the 0 V enable-0 command), not WATCHDOG."""
    node, drive, daemon = _start(procs, tmp_path, channel, {"auto_recover": True})
    with node:
        node.pump(time.monotonic() + 1.2)  # the shipped limits in force for more than a second
        assert run_cli(["estop", "--target", "ctrl", "--can-channel", channel]).returncode == 0
        hb = node.wait_for("CTRL_HEARTBEAT", 2.0, pred=lambda v: v["state"] == SAFE_STOP and v["reason"] == R_ESTOP)
        assert hb is not None and hb["latched"] == 1
        node.clear()
        node.pump(time.monotonic() + 1.5)
        hbs = [v for _, v in node.seen["CTRL_HEARTBEAT"]]
        cmds = [v for _, v in node.seen["VOLTAGE_CMD"]]
        assert len(hbs) >= 10 and len(cmds) >= 500
        assert all(v["state"] == SAFE_STOP and v["reason"] == R_ESTOP and v["latched"] == 1 for v in hbs)
        assert all(v["enable"] == 0 and v["voltage"] == 0.0 for v in cmds)
        assert run_cli(["clear", "--can-channel", channel]).returncode == 0  # once
        wait_running(node, daemon, timeout=3.0)
        node.clear()
        node.pump(time.monotonic() + 1.0)
        modes = [v["mode"] for _, v in node.seen["CTRL_STATUS"]]
        assert len(modes) >= 300 and set(modes) == {0}  # on the sensor: no detection from the restart
        os.kill(daemon.pid, signal.SIGTERM)
        assert daemon.wait(5) == 0
        node.clear()
        node.pump(time.monotonic() + 0.5)
        dhb = [v for _, v in node.seen["DRIVE_HEARTBEAT"]]
        assert dhb and dhb[-1]["state"] == DISABLED, dhb[-1:]


def test_sigterm_of_the_drive_ends_at_0_v_with_its_last_heartbeat(bus_env, channel, procs, tmp_path):
    node, drive, daemon = _start(procs, tmp_path, channel)
    with node:
        node.pump(time.monotonic() + 0.3)
        enabled = [v for _, v in node.seen["DRIVE_HEARTBEAT"]]
        assert enabled and enabled[-1]["state"] == ENABLED
        node.clear()
        os.kill(drive.pid, signal.SIGTERM)
        assert drive.wait(5) == 0
        node.pump(time.monotonic() + 0.5)
        last = [v for _, v in node.seen["DRIVE_HEARTBEAT"]]
        assert last and last[-1]["state"] == DISABLED  # its last word: off, 0 V
        hb = node.wait_for("CTRL_HEARTBEAT", 1.0, pred=lambda v: v["state"] == SAFE_STOP)
        assert hb is not None and hb["reason"] in (1, 2)  # drive_heartbeat_lost or samples_missing


def test_the_drive_judges_its_watchdog_at_bus_time_after_a_stalled_read(bus_env, channel, procs, tmp_path):
    """The drive process stopped for 60 ms (3x its 20 ms watchdog) while the controller
    keeps commanding (missing_limit 1000 keeps it RUNNING without samples): the commands
    were on the bus in time, so the drive, reading them all at once, must not trip. A
    trip is allowed only for a gap in the commands' own bus stamps longer than the
    watchdog (a stall of the controller itself: this VM has them)."""
    node, drive, daemon = _start(procs, tmp_path, channel, {"missing_limit": 1000})
    with node:
        node.pump(time.monotonic() + 0.5)
        trips0 = node.wait_for("DRIVE_HEARTBEAT", 1.0)["watchdog_trips"]
        node.clear()
        for _ in range(3):
            os.kill(drive.pid, signal.SIGSTOP)
            time.sleep(0.06)
            os.kill(drive.pid, signal.SIGCONT)
            node.pump(time.monotonic() + 0.3)
        node.pump(time.monotonic() + 0.3)
        stamps = node.stamps["VOLTAGE_CMD"]
        gaps = sum(1 for a, b in zip(stamps, stamps[1:]) if b - a > 0.02)
        hb = [v for _, v in node.seen["DRIVE_HEARTBEAT"]]
    assert len(stamps) > 400 and hb
    assert hb[-1]["watchdog_trips"] - trips0 <= gaps, (hb[-1], gaps)
    if gaps == 0:
        assert hb[-1]["state"] == ENABLED
