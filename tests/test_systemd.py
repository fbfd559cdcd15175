"""The systemd units: `systemd-analyze verify`, the directives the issue asks for, and the
drive's side of the notify protocol (the daemon's is in test_daemon.py)."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from tests.support.common import ROOT, SMOFC, write_config

UNITS = ("smofc.service", "smofc-drive.service")


def _installed_copy(tmp_path: Path) -> list[Path]:
    """The units with ExecStart pointing at this checkout's venv (verify checks that the
    binary exists; on a rig it is /usr/local/bin/smofc, see docs/guide/daemon.md)."""
    exe = ROOT / ".venv" / "bin" / "smofc"
    out = []
    for u in UNITS:
        text = (ROOT / "configs" / "systemd" / u).read_text().replace("/usr/local/bin/smofc", str(exe))
        p = tmp_path / u
        p.write_text(text)
        out.append(p)
    return out


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_units_verify(tmp_path):
    paths = _installed_copy(tmp_path)
    r = subprocess.run(["systemd-analyze", "verify", *map(str, paths)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "error" not in (r.stdout + r.stderr).lower()


@pytest.mark.parametrize("unit", UNITS)
def test_units_carry_the_required_directives(unit):
    text = (ROOT / "configs" / "systemd" / unit).read_text()
    for needle in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "CPUSchedulingPolicy=fifo", "LimitRTPRIO=",
                   "LimitMEMLOCK=", "After=sys-subsystem-net-devices-vcan0.device", "User=smofc",
                   "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK", "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK",
                   "NoNewPrivileges=yes", "ProtectSystem=strict", "ProtectHome=yes", "PrivateTmp=yes"):
        assert needle in text, needle
    # least privilege: no root, and these two capabilities only (real-time scheduling, mlock)
    assert "User=root" not in text and text.count("CapabilityBoundingSet=") == 1


def test_drive_notifies_ready_and_watchdog(bus_env, channel, procs, tmp_path):
    path = str(tmp_path / "n.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(15.0)
    cfg = write_config(tmp_path, "drive.yaml", {"can": {"interface": "localbus", "channel": channel}})
    import os

    env = os.environ.copy()
    env.update({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"})
    log = open(tmp_path / "drive.log", "wb")
    p = subprocess.Popen(SMOFC + ["drive", "--config", str(cfg)], stdout=log, stderr=subprocess.STDOUT, env=env)
    procs.procs.append(p)
    got = []
    try:
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end and sum("WATCHDOG=1" in g for g in got) < 2:
            got.append(sock.recv(4096).decode())
    finally:
        sock.close()
    assert "READY=1" in got[0]
    assert sum("WATCHDOG=1" in g for g in got) >= 2
