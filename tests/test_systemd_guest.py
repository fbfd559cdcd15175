"""The shipped units under a real systemd as PID 1 against the drive emulator on vcan0.

scripts/test.sh boots a guest with systemd as init (scripts/vm/run.sh --systemd) and
runs this module there as systemd's own transient unit; ``scripts/install-service.sh
venv`` ran on the host before (the guest has no package registry), and this module runs
``scripts/install-service.sh system``, the recipe of docs/guide/daemon.md, itself. vcan0 is created by
systemd-networkd from configs/networkd, not by the harness, and the units wait for its
device unit. The guest's slowness is given two things, said where they are set: the
20 ms period of tests/test_socketcan.py, and start and stop timeouts (imports ~40x slower)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
import yaml

from smofc_common.config import deep_merge
from tests.support.common import ROOT, wait_for
from tests.support.bus_node import BusNode
from tests.support.guest import GUEST_TIMING

pytestmark = pytest.mark.systemd

DRIVE, CTRL = "smofc-drive.service", "smofc.service"
DRIVE_DISABLED, DRIVE_WATCHDOG = 0, 2
#: a start in the guest: Python's imports alone take ~20 s there (measured), the unit's
#: default TimeoutStartSec 90 s is a native figure
GUEST_START_TIMEOUT_S = 600
#: a stop in the guest: the units' TimeoutStopSec (2 s, 5 s) are native figures, and a
#: SIGKILL at the limit would hide whether the shutdown path ended at 0 V
GUEST_STOP_TIMEOUT_S = 60


def sh(*args: str, check: bool = True, timeout: float = 900) -> str:
    r = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, (args, r.stdout[-2000:], r.stderr[-2000:])
    return r.stdout.strip()


def prop(unit: str, name: str) -> str:
    return sh("systemctl", "show", "-p", name, "--value", unit)


def journal(unit: str) -> str:
    return sh("journalctl", "-u", unit, "--no-pager", "-o", "cat")


@pytest.fixture(scope="module")
def installed():
    comm = Path("/proc/1/comm").read_text().strip()
    if comm != "systemd":
        pytest.fail(f"PID 1 is {comm!r}, not systemd: scripts/test.sh runs this module in the guest "
                    "(scripts/vm/run.sh --systemd)", pytrace=False)
    sh("bash", str(ROOT / "scripts" / "install-service.sh"), "system")
    # the guest's period (tests/test_socketcan.py), as an operator edits /etc/smofc
    for name, role in (("drive.yaml", "drive"), ("default.yaml", "daemon")):
        p = Path("/etc/smofc") / name
        p.write_text(yaml.safe_dump(deep_merge(yaml.safe_load(p.read_text()), GUEST_TIMING[role])))
    for unit in (DRIVE, CTRL):
        d = Path(f"/etc/systemd/system/{unit}.d")
        d.mkdir(exist_ok=True)
        (d / "guest.conf").write_text(f"[Service]\nTimeoutStartSec={GUEST_START_TIMEOUT_S}\n"
                                      f"TimeoutStopSec={GUEST_STOP_TIMEOUT_S}\n"
                                      # a watchdog's SIGABRT waits in a stopped process; the
                                      # SIGKILL after it keeps the units' own 2 s scale
                                      "TimeoutAbortSec=5\n")
    sh("systemctl", "daemon-reload")
    # networkd made vcan0 from configs/networkd (the harness did not)
    assert wait_for(lambda: Path("/sys/class/net/vcan0").exists(), 60.0), sh("networkctl", check=False)
    node = BusNode("vcan0", interface="socketcan")
    yield node
    node.close()
    sh("systemctl", "stop", CTRL, DRIVE, check=False)


def test_both_units_start_ready_active_with_status_and_journal(installed):
    t0 = time.monotonic()
    sh("systemctl", "start", DRIVE, CTRL)  # Type=notify: returns once each sent READY=1
    start_s = time.monotonic() - t0
    assert sh("systemctl", "is-active", DRIVE, CTRL).split() == ["active", "active"]
    # READY=1 comes from the daemon after its first good cycle: RUNNING at once
    status = prop(CTRL, "StatusText")
    assert status.startswith("RUNNING") and "mode=SENSOR" in status, (status, start_s)
    assert prop(DRIVE, "StatusText") == "drive up"
    assert "WAIT_DRIVE -> RUNNING" in journal(CTRL)
    # ordered after the device networkd created
    assert "sys-subsystem-net-devices-vcan0.device" in prop(CTRL, "After")
    assert prop("sys-subsystem-net-devices-vcan0.device", "ActiveState") == "active"
    # the least privilege the unit asks for is what the process has
    pid = prop(CTRL, "MainPID")
    st = Path(f"/proc/{pid}/status").read_text()
    uid = int(next(ln.split()[1] for ln in st.splitlines() if ln.startswith("Uid:")))
    assert uid == int(sh("id", "-u", "smofc"))
    assert sh("chrt", "-p", pid).splitlines()[0].endswith("SCHED_FIFO")
    hb = installed.wait_for("DRIVE_HEARTBEAT", 5.0, pred=lambda v: v["state"] == 1)  # ENABLED
    assert hb is not None


def test_sigkill_of_the_daemon_restarts_it_and_the_motor_waits_for_the_latch_acknowledged(installed):
    n0 = int(prop(CTRL, "NRestarts"))
    sh("systemctl", "kill", "-s", "SIGKILL", CTRL)
    # the drive latches 0 V by itself (its watchdog: no commands)
    assert installed.wait_for("DRIVE_HEARTBEAT", 10.0, pred=lambda v: v["state"] == DRIVE_WATCHDOG) is not None
    assert wait_for(lambda: int(prop(CTRL, "NRestarts")) == n0 + 1 and prop(CTRL, "ActiveState") == "active",
                    GUEST_START_TIMEOUT_S, step=1.0), (prop(CTRL, "NRestarts"), prop(CTRL, "ActiveState"))
    assert prop(CTRL, "StatusText").startswith("RUNNING")
    # the new daemon energised the motor only after its enable = 0 commands released the
    # latch (docs/guide/daemon.md: a controller that merely resumes cannot re-energise the motor)
    drive_log = journal(DRIVE)
    tail = drive_log[drive_log.rindex("watchdog: no VOLTAGE_CMD"):]
    ack, enabled = tail.find("watchdog latch acknowledged"), tail.find("enabled")
    assert 0 <= ack < enabled, tail[-2000:]


def test_a_stopped_daemon_is_killed_by_its_watchdog_and_restarted(installed):
    n0 = int(prop(CTRL, "NRestarts"))
    sh("systemctl", "kill", "-s", "SIGSTOP", CTRL)
    assert wait_for(lambda: int(prop(CTRL, "NRestarts")) == n0 + 1 and prop(CTRL, "ActiveState") == "active",
                    GUEST_START_TIMEOUT_S, step=1.0), (prop(CTRL, "NRestarts"), prop(CTRL, "ActiveState"))
    assert "Watchdog timeout" in sh("journalctl", "--no-pager", "-u", CTRL), journal(CTRL)[-2000:]
    assert prop(CTRL, "StatusText").startswith("RUNNING")


def test_systemctl_stop_leaves_the_drive_at_0_v_with_enable_off(installed):
    sh("systemctl", "stop", CTRL)
    t_stopped = time.time()  # bus stamps are CLOCK_REALTIME
    assert prop(CTRL, "ActiveState") == "inactive"
    # the daemon's last commands: 0 V, enable 0; the drive is DISABLED (not its watchdog).
    # Only heartbeats stamped after the stop: the tap's socket still holds older ones.
    installed.clear()
    installed.pump(time.monotonic() + 1.5)
    states = {
        v["state"]
        for (_, v), stamp in zip(installed.seen["DRIVE_HEARTBEAT"], installed.stamps["DRIVE_HEARTBEAT"])
        if stamp >= t_stopped
    }
    assert states == {DRIVE_DISABLED}, states
    assert "stopped: last command 0 V, enable off" in journal(CTRL)
    sh("systemctl", "stop", DRIVE)
    assert "drive stopped at 0 V" in journal(DRIVE)
