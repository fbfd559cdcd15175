"""Fixtures: a private bus directory per test, processes stopped by pid, a time limit.
The helpers the tests import are in tests/support/."""

from __future__ import annotations

import signal
import uuid

import pytest

from tests.support.common import GUEST, TEST_TIMEOUT_S, Procs, require_vcan0


def pytest_configure(config):
    if GUEST:
        from tests.support.guest import tap_realtime

        why = tap_realtime()  # the taps keep up with the stack they watch (tests/support/guest.py)
        if why:
            print(why)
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
        raise TimeLimitExceeded(f"{request.node.nodeid} ran past {TEST_TIMEOUT_S:g} s (tests/support/common.py "
                                "TEST_TIMEOUT_S)")

    old = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, TEST_TIMEOUT_S)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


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


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.stop_all()
