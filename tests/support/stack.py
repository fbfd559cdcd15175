"""Start the stack's real processes on a test's private channel: `smofc drive`, `smofc run`."""

from __future__ import annotations

import os
import subprocess

from smofc_common.config import deep_merge
from tests.support.common import SMOFC, write_config
from tests.support.bus_node import BusNode

NO_FRICTION = {"friction": {"Tc": 0.0, "Ts": 0.0}, "ripple": []}


#: The test process plays the controller in plain Python next to the drive and the CLI
#: on two cores; a 20 ms stall of the test is possible, so tests that are not about the
#: watchdog give it more room. Its 20 ms default is tested with exact times in process
#: (tests/test_drive_node.py) and over the bus with a margin (test_watchdog_...).
TEST_CMD_TIMEOUT = 0.5


def start_drive(procs, tmp_path, channel: str, extra: dict | None = None, name: str = "drive", node_id: int = 1,
                listen: tuple[int, ...] | None = None):
    """Start the drive (``smofc drive --node node_id``) and return (process, tap) once its
    first heartbeat is heard; the tap decodes ``listen``'s frames (default: node_id's)."""
    base = {"can": {"interface": "localbus", "channel": channel}, "drive": {"cmd_timeout_s": TEST_CMD_TIMEOUT}}
    cfg = deep_merge(base, extra or {})
    path = write_config(tmp_path, f"{name}.yaml", cfg)
    node = BusNode(channel, listen=listen or (node_id,))
    p = procs.start(SMOFC + ["drive", "--config", str(path), "--node", str(node_id)], name=name)
    if node.wait_all("DRIVE_HEARTBEAT", (node_id,), timeout=15.0):
        node.close()
        raise AssertionError(f"drive sent no heartbeat; log: {open(p.log_path).read()[-2000:]}")
    return p, node


RUNNING, SAFE_STOP = 2, 3


def start_daemon(procs, tmp_path, channel, extra=None, env=None, name="daemon", args=()):
    cfg = {"can": {"interface": "localbus", "channel": channel}}
    for k, v in (extra or {}).items():
        cfg[k] = v
    path = write_config(tmp_path, f"{name}.yaml", cfg)
    kw = {}
    if env:
        e = os.environ.copy()
        e.update(env)
        kw["env"] = e
    if kw:
        log = open(tmp_path / f"{name}.log", "wb")
        p = subprocess.Popen(SMOFC + ["run", "--config", str(path), *args], stdout=log, stderr=subprocess.STDOUT, **kw)
        p.log_path = log.name
        procs.procs.append(p)
    else:
        p = procs.start(SMOFC + ["run", "--config", str(path), *args], name=name)
    return p


def wait_running(node, p, timeout=20.0):
    hb = node.wait_for("CTRL_HEARTBEAT", timeout, pred=lambda v: v["state"] == RUNNING)
    assert hb is not None, open(p.log_path).read()[-3000:]
    return hb
