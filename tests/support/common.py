"""What every test uses: the tree, the CLI, the guest flag, processes stopped by pid,
configs, one-line errors, waiting. conftest.py holds the fixtures; tests import helpers
from tests/support/ only (tests/test_layers.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml


ROOT = Path(__file__).resolve().parents[2]
SMOFC = [sys.executable, "-m", "smofc.cli"]
#: inside the emulated SocketCAN guest (scripts/vm/run.sh sets it): Python runs ~17x and
#: imports ~40x slower there (measurements.md), so a process takes that much longer to
#: come up. Only start-up waits use this; no bound on behaviour does.
GUEST = os.environ.get("SMOFC_GUEST") == "1"
#: how long a started process may take to be up (heard on the bus), s
START_S = 240.0 if GUEST else 20.0


def vcan0_up() -> bool:
    """AF_CAN in this kernel and vcan0 up (or at least present)."""
    import socket as _s

    try:
        with _s.socket(_s.AF_CAN, _s.SOCK_RAW, _s.CAN_RAW) as s:
            s.bind(("vcan0",))
        return True
    except (AttributeError, OSError):
        return False


#: a test longer than this fails, naming itself (a hang must not hold CI until its limit);
#: the longest test here takes ~95 s (tests/test_identify.py); in the guest the whole run
#: of its 22 tests takes ~480 s, and a stuck one must fail inside the guest's own limit
#: (scripts/vm/run.sh, SMOFC_VM_TIMEOUT 1500 s) for the rest to run and report
TEST_TIMEOUT_S = 900.0 if GUEST else 300.0


def require_vcan0() -> str:
    """vcan0, or a failure saying where these tests run: never a skip (an untested promise)."""
    if not vcan0_up():
        pytest.fail("vcan0 is not up in this kernel: scripts/test.sh runs the vcan tests in the guest "
                    "(scripts/vm/run.sh .venv/bin/python -m pytest -m vcan)", pytrace=False)
    return "vcan0"


class Procs:
    """Processes a test started; all are stopped by pid at teardown."""

    def __init__(self, tmp_path: Path):
        self.tmp = tmp_path
        self.procs: list[subprocess.Popen] = []
        #: pids of processes our children started (telemetry, Rerun server): stopped last
        self.pids: list[int] = []

    def start(self, args: list[str], name: str = "proc", **kw) -> subprocess.Popen:
        log = open(self.tmp / f"{name}-{len(self.procs)}.log", "wb")
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=os.environ.copy(), **kw)
        p.log_path = log.name  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def stop(self, p: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        if p.poll() is None:
            os.kill(p.pid, sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                try:
                    p.wait(KILL_WAIT_S)
                except subprocess.TimeoutExpired:
                    # not even SIGKILL ends it: stuck in the kernel (seen once in the guest:
                    # a drive that outlived its test and hung the rest); say so, do not hang
                    raise AssertionError(f"pid {p.pid} ({' '.join(map(str, p.args))[:120]}) survived SIGKILL "
                                         f"for {KILL_WAIT_S:g} s: {_proc_state(p.pid)}") from None
        return p.returncode

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            self.stop(p)
        for pid in self.pids:  # they exit by themselves once their parent is gone; make sure
            if wait_for(lambda pid=pid: not _alive(pid), 10.0):
                continue
            try:
                if os.getpgid(pid) == pid:
                    os.killpg(pid, signal.SIGKILL)  # a session leader (the Rerun server): its children too
                else:
                    os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


#: how long a SIGKILLed process may take to be gone (a big Python process's teardown in
#: the emulated guest: ~1 s)
KILL_WAIT_S = 30.0


def _proc_state(pid: int) -> str:
    """A process's state and kernel wait channel, from /proc (why it does not die)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        with open(f"/proc/{pid}/wchan") as f:
            wchan = f.read().strip()
        return f"state {state}, waiting in {wchan or '-'}"
    except OSError as exc:
        return f"its /proc entry unreadable ({exc})"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (its parent, one of ours, has not reaped it yet) is gone for us
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def write_config(tmp_path: Path, name: str, data: dict) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def run_cli(args: list[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        SMOFC + args, capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=os.environ.copy()
    )


def assert_one_line_error(r: subprocess.CompletedProcess, needle: str) -> None:
    """The brief's rule for bad input: exit 2, one line on stderr naming it, no traceback."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def wait_for(pred, timeout: float, step: float = 0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()
