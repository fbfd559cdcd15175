"""What every test uses: the tree, the CLI, the guest flag, processes stopped by pid,
configs, one-line errors, waiting. conftest.py holds the fixtures; tests import helpers
from tests/support/ only (tests/test_layers.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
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
        """Stop one process: ``sig``, then SIGKILL after ``timeout`` s (:meth:`stop_many`)."""
        self.stop_many([p], sig, timeout)
        return p.returncode

    def stop_many(self, procs: list[subprocess.Popen], sig: int = signal.SIGTERM, timeout: float = 5.0) -> None:
        """Stop these together: ``sig`` to each (and SIGCONT, so that one a test froze with
        SIGSTOP handles it: a drive then leaves at 0 V), then SIGKILL to each left after
        ``timeout`` s; every one signalled before any is waited for, every one waited for
        before any is reported. One after the other, a process that would not die held the
        rest: in a CI run a frozen drive of the guest's three-axis test, SIGKILLed, was still
        running (state R) 30 s later, and the two live drives, to be stopped after it, were
        left running into the next tests, whose frames they spoiled. There the drives are
        SCHED_FIFO and use both of the guest's CPUs; what is left running when one will not
        die is reported (:func:`_census`)."""
        live = [p for p in procs if p.poll() is None]
        for p in live:
            _signal(p.pid, sig)
            _signal(p.pid, signal.SIGCONT)
        left = _wait_all(live, timeout)
        for p in left:
            _signal(p.pid, signal.SIGKILL)
        left = _wait_all(left, KILL_WAIT_S)
        if left:
            # not even SIGKILL ends them: say how each stands and what else runs, do not hang
            raise AssertionError(f"survived SIGKILL for {KILL_WAIT_S:g} s: "
                                 + "; ".join(f"pid {p.pid} ({' '.join(map(str, p.args))[:120]}): {_proc_state(p.pid)}"
                                             for p in left) + f"; beside them: {_census()}")

    def stop_all(self) -> None:
        self.stop_many(list(reversed(self.procs)))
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


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def _wait_all(procs: list[subprocess.Popen], timeout: float) -> list[subprocess.Popen]:
    """Wait up to ``timeout`` s in all for these to end; those still running."""
    end = time.monotonic() + timeout
    left = []
    for p in procs:
        try:
            p.wait(max(end - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            left.append(p)
    return left


#: how long a SIGKILLed process may take to be gone (a big Python process's teardown in
#: the emulated guest: ~1 s)
KILL_WAIT_S = 30.0


def _proc_state(pid: int) -> str:
    """A process's state, wait channel, scheduling and CPU time, and its kernel stack where
    readable (root), from /proc: why it does not die."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            st = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/wchan") as f:
            wchan = f.read().strip()
    except OSError as exc:
        return f"its /proc entry unreadable ({exc})"
    # stat fields after the name: state 0, utime 11, stime 12, rt_priority 37, policy 38
    tick = os.sysconf("SC_CLK_TCK")
    out = (f"state {st[0]}, waiting in {wchan or '-'}, policy {st[38]} rt priority {st[37]}, "
           f"CPU {(int(st[11]) + int(st[12])) / tick:.1f} s")
    try:
        with open(f"/proc/{pid}/stack") as f:
            out += ", kernel stack " + " < ".join(line.split()[-1] for line in f.read().splitlines()[:8])
    except OSError:
        pass
    return out


def _census() -> str:
    """The load and every runnable or real-time process (pid, name, state, policy, rt
    priority, CPU time s), from /proc."""
    rows = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                raw = f.read()
        except OSError:
            continue
        name = raw[raw.index("(") + 1:raw.rindex(")")]
        st = raw.rsplit(")", 1)[1].split()
        if st[0] == "R" or st[38] != "0":
            rows.append(f"{d} {name} {st[0]} pol {st[38]} rt {st[37]} cpu "
                        f"{(int(st[11]) + int(st[12])) / os.sysconf('SC_CLK_TCK'):.1f}")
    try:
        with open("/proc/loadavg") as f:
            load = f.read().strip()
    except OSError:
        load = "?"
    return f"loadavg {load}; " + ", ".join(rows)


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


def run_cli(args: list[str], timeout: float = 30.0, tap=None) -> subprocess.CompletedProcess:
    """``smofc ARGS`` to its end. ``tap``: a test's bus node that goes on reading the bus
    meanwhile (its ``pump``), as a CAN tool beside a tool would: a local-bus tap that stops
    reading for a tool's ~1 s start-up fills its senders' queues to it, and they drop its
    frames (counted at the sender: the daemon's ``bus.tx_dropped``)."""
    if tap is None:
        return subprocess.run(
            SMOFC + args, capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=os.environ.copy()
        )
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(SMOFC + args, stdout=out, stderr=err, text=True, cwd=ROOT, env=os.environ.copy())
        deadline = time.monotonic() + timeout
        while p.poll() is None:
            if time.monotonic() > deadline:
                p.kill()
                p.wait()
                raise subprocess.TimeoutExpired(SMOFC + args, timeout)
            tap.pump(time.monotonic() + 0.02)
        out.seek(0)
        err.seek(0)
        return subprocess.CompletedProcess(SMOFC + args, p.returncode, out.read(), err.read())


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
