"""The test helpers' promise: every process a test started is stopped by its pid, together,
whatever state it is in (tests/support/common.py, Procs)."""

from __future__ import annotations

import os
import signal
import sys

import pytest

from tests.support.common import wait_for

#: a process that notes when SIGTERM reaches it (CLOCK_MONOTONIC, the same clock in every
#: process) and carries on: only SIGKILL ends it
STUBBORN = """
import signal, sys, time
path = sys.argv[1]
signal.signal(signal.SIGTERM, lambda *a: open(path, "a").write(f"{time.monotonic()}\\n"))
open(path + ".up", "w").close()
while True:
    time.sleep(1)
"""
#: a process that leaves cleanly on SIGTERM, as a drive does (0 V, exit 0): a handled
#: signal, so a frozen one holds it pending until continued (an unhandled SIGTERM would
#: kill it frozen or not)
CLEAN = """
import signal, sys, time
signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
open(sys.argv[1], "w").close()
time.sleep(600)
"""


@pytest.mark.quick
def test_every_process_is_signalled_before_any_is_waited_for_and_a_frozen_one_still_leaves(procs, tmp_path):
    """Two processes that ignore SIGTERM, and one frozen with SIGSTOP: each is gone, the
    stubborn ones by SIGKILL, the frozen one by the SIGTERM it handles once continued. The
    SIGTERMs reached the stubborn ones together: stopped one after the other, the second
    would have had its SIGTERM only after the first's `timeout` had passed. (The fixture's
    teardown stops them too should an assertion fail first.)"""
    notes = [tmp_path / f"term-{i}" for i in range(2)]
    stubborn = [procs.start([sys.executable, "-c", STUBBORN, str(n)], name=f"stubborn{i}")
                for i, n in enumerate(notes)]
    frozen = procs.start([sys.executable, "-c", CLEAN, str(tmp_path / "frozen.up")], name="frozen")
    assert wait_for(lambda: all((n.parent / (n.name + ".up")).exists() for n in notes)
                    and (tmp_path / "frozen.up").exists(), 20.0)
    os.kill(frozen.pid, signal.SIGSTOP)
    timeout = 3.0
    procs.stop_many([*stubborn, frozen], timeout=timeout)
    assert [p.returncode for p in stubborn] == [-signal.SIGKILL] * 2
    assert frozen.returncode == 0  # continued, it took its SIGTERM and left, not killed
    times = [float(n.read_text().split()[0]) for n in notes]
    # one after the other they would be `timeout` apart at least (the helper waits that long
    # for the first before it signals the second)
    assert max(times) - min(times) < timeout, times


@pytest.mark.quick
def test_stop_all_stops_every_process_of_the_test(procs, tmp_path):
    """What the fixture's teardown calls, called here (once more at teardown: a no-op)."""
    ups = [tmp_path / f"p{i}.up" for i in range(3)]
    ps = [procs.start([sys.executable, "-c", CLEAN, str(u)], name=f"p{i}") for i, u in enumerate(ups)]
    assert wait_for(lambda: all(u.exists() for u in ups), 20.0)
    os.kill(ps[1].pid, signal.SIGSTOP)
    procs.stop_all()
    # each took its SIGTERM and left, the frozen one too (not left for the SIGKILL)
    assert [p.returncode for p in ps] == [0] * 3
