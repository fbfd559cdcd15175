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


def pytest_configure(config):
    config.addinivalue_line("markers", "vcan: needs SocketCAN with vcan0 up; scripts/test.sh runs these in the guest "
                                       "(scripts/vm/run.sh) where this kernel has none")
    config.addinivalue_line("markers", "systemd: needs systemd as PID 1 (scripts/vm/run.sh --systemd boots it)")
    config.addinivalue_line("markers", "lockstep: computation only, no real-time process (scripts/test.sh runs these "
                                       "on every CPU with pytest-xdist, the rest one at a time)")
    config.addinivalue_line("markers", "dask: computation only, but a study on every CPU itself (Dask workers): "
                                       "scripts/test.sh runs these one at a time, beside the guest")
    config.addinivalue_line("markers", "slow: a lockstep test of tens of seconds (a study, an experiment, a long run)")
    config.addinivalue_line("markers", "quick: set here on every lockstep test not marked slow: `scripts/test.sh -m "
                                       "quick`, the development loop (about a minute on two CPUs)")


#: a test longer than this fails, naming itself (a hang must not hold CI until its limit);
#: the longest test here takes ~95 s (tests/test_identify.py), the guest's ~120 s natively
#: x 17-25
TEST_TIMEOUT_S = 3000.0 if GUEST else 300.0


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("lockstep") and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.quick)


class TimeLimitExceeded(BaseException):
    """Raised in the test's thread when it runs past TEST_TIMEOUT_S (a BaseException: a
    test's own ``except Exception`` must not swallow it)."""


@pytest.fixture(autouse=True)
def _test_timeout(request):
    def _expired(_signum, _frame):
        raise TimeLimitExceeded(f"{request.node.nodeid} ran past {TEST_TIMEOUT_S:g} s (tests/conftest.py TEST_TIMEOUT_S)")

    old = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, TEST_TIMEOUT_S)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def require_vcan0() -> str:
    """vcan0, or a failure saying where these tests run: never a skip (an untested promise)."""
    if not vcan0_up():
        pytest.fail("vcan0 is not up in this kernel: scripts/test.sh runs the vcan tests in the guest "
                    "(scripts/vm/run.sh .venv/bin/python -m pytest -m vcan)", pytrace=False)
    return "vcan0"


@pytest.fixture
def vcan0():
    return require_vcan0()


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
