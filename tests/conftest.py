"""Fixtures: a private bus directory per test, and processes stopped by pid."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SMOFC = [sys.executable, "-m", "smofc.cli"]


@pytest.fixture
def bus_env(tmp_path, monkeypatch):
    """A bus directory of this test's own, for this process and every child."""
    d = tmp_path / "bus"
    monkeypatch.setenv("SMOFC_BUS_DIR", str(d))
    return d


@pytest.fixture
def channel():
    return "t" + uuid.uuid4().hex[:10]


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
                p.wait()
        return p.returncode

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            self.stop(p)
        for pid in self.pids:  # they exit by themselves once their parent is gone; make sure
            if wait_for(lambda: not _alive(pid), 10.0):
                continue
            try:
                if os.getpgid(pid) == pid:
                    os.killpg(pid, signal.SIGKILL)  # a session leader (the Rerun server): its children too
                else:
                    os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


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


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.stop_all()


def write_config(tmp_path: Path, name: str, data: dict) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def run_cli(args: list[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(SMOFC + args, capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=os.environ.copy())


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
