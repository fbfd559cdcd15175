"""smofc.client against the real stack: `smofc drive` and `smofc run` on a private local
bus, the blocking and the asyncio client in the test's process, the documentation's
examples as the scripts a user runs. The errors with the real nodes that cause them."""

from __future__ import annotations

import asyncio
import csv
import subprocess
import sys
import time

import can
import pytest

from smofc.client import AsyncClient, BadParameter, BusFailed, Client, ClientTimeout, NoAnswer, Refused
from smofc_protocol.protocol import PROTOCOL_VERSION
from tests.support.common import ROOT
from tests.support.stack import start_daemon, start_drive, wait_running


COMMISSIONING_S = 3.5


@pytest.fixture
def stack(bus_env, channel, procs, tmp_path):
    # no DRIVE_TRUTH: fewer frames on two cores; the client does not read it
    drive, tap = start_drive(procs, tmp_path, channel, {"drive": {"send_truth": False}})
    daemon = start_daemon(procs, tmp_path, channel)
    with tap:
        wait_running(tap, daemon)
    # past the default's 3 s commissioning window (rls.commissioning_s): the sensor is
    # trusted in it, and an injected fault would not switch the feedback
    time.sleep(COMMISSIONING_S)
    return drive, daemon


def _w_ref_is(rpm: float):
    def w_ref_is(axes) -> bool:
        w = axes[1].w_ref_rpm
        return w is not None and abs(w - rpm) < 0.01  # the DBC's 0.01 rpm
    return w_ref_is


def test_the_blocking_client_runs_an_experiment_on_the_stack(stack, channel):
    with Client(channel=channel) as c:
        nodes = c.discover()
        assert sorted((n.node, n.role, n.protocol) for n in nodes) == [
            (1, "controller", PROTOCOL_VERSION), (1, "drive", PROTOCOL_VERSION)]
        st = c.status(1)
        assert (st.state, st.mode, st.drive_state, st.reason) == ("RUNNING", "SENSOR", "ENABLED", "none")
        assert st.w_meas_rpm is not None and st.current_a is not None and st.counters.overruns is not None
        skipped0 = st.counters.missed_cycles
        stream = c.signals(1)
        assert c.set_speed(150.0, profile="ramp_hold", ramp_s=0.3) == 1
        c.wait_for(_w_ref_is(150.0), timeout=3.0)
        assert c.inject("abrupt", magnitude_rpm=60.0) == 1
        axes = c.wait_for(lambda a: a[1].mode == "ESTIMATED", timeout=2.0)
        assert axes[1].drive_fault == "abrupt"
        c.inject("clear")
        time.sleep(0.35)  # CTRL_TIMING (10 Hz) reports every skip of the window
        skipped = c.status(1).counters.missed_cycles - skipped0
        stream.close()
        samples = list(stream)
        losses = stream.losses()
    # every tick of the window: counters in steps of one but where the loop itself skipped
    # a period (CTRL_TIMING's missed_cycles); nothing dropped for a slow consumer
    assert len(samples) > 500 and losses.overflow == 0 and losses.restarts == 0
    assert losses.gaps <= skipped, (losses, skipped)
    refs = [s.w_ref_rpm for s in samples if s.w_ref_rpm is not None]
    # the default's ramp to 100 rpm, then the new ramp from 0 (ramp_hold is 0 -> speed) up to 150, held
    start = max(i for i in range(1, len(refs)) if refs[i] < refs[i - 1] - 1.0)
    assert refs[start - 1] <= 100.01 and refs[start] < 10.0
    ramp = refs[start:]
    assert ramp[-1] == pytest.approx(150.0, abs=0.01) and all(b >= a - 0.01 for a, b in zip(ramp, ramp[1:]))
    modes = [s.mode for s in samples]
    assert "ESTIMATED" in modes and modes[0] == "SENSOR"


def test_estop_and_clear_from_the_client(stack, channel):
    with Client(channel=channel) as c:
        c.estop()
        axes = c.wait_for(lambda a: a[1].drive_state == "ESTOP" and a[1].state == "SAFE_STOP", timeout=2.0)
        assert axes[1].latched
        c.clear()
        c.wait_for(lambda a: a[1].state == "RUNNING" and a[1].drive_state == "ENABLED", timeout=10.0)


def test_the_asyncio_client_reads_and_acts_while_it_streams(stack, channel):
    async def main():
        async with AsyncClient(channel=channel) as c:
            assert {(n.node, n.role) for n in await c.discover()} == {(1, "drive"), (1, "controller")}
            stream = c.signals(1)

            async def take(n):
                return [s async for s, _ in zip_n(stream, n)]

            # one task streams while the other acts: the loop is never blocked by the bus
            got, node = await asyncio.gather(take(600), c.set_speed(120.0))
            assert node == 1
            await c.wait_for(_w_ref_is(120.0), timeout=3.0)
            await c.inject("abrupt", magnitude_rpm=60.0)
            await c.wait_for(lambda a: a[1].mode == "ESTIMATED", timeout=2.0)
            await c.inject("clear")
            st = await c.status(1)
            stream.close()
            return got, st, stream.losses()

    got, st, losses = asyncio.run(main())
    assert len(got) == 600 and losses.overflow == 0
    counters = [s.counter for s in got]
    assert all(0 < (b - a) & 0xFFFF < 50 for a, b in zip(counters, counters[1:]))  # in order, none twice
    assert st.state == "RUNNING" and st.w_ref_rpm == pytest.approx(120.0, abs=0.01)


async def zip_n(stream, n):
    i = 0
    async for s in stream:
        yield s, i
        i += 1
        if i == n:
            return


def test_what_goes_wrong_is_an_error_naming_the_call(bus_env, channel, procs, tmp_path):
    with Client(channel=channel) as c:  # nobody on the bus yet
        assert c.discover(timeout=0.4) == []
        with pytest.raises(NoAnswer, match=r"status\(\): no node heard"):
            c.status()
        with pytest.raises(NoAnswer, match=r"inject\('abrupt'\): no drive heard"):
            c.inject("abrupt")
        with pytest.raises(ClientTimeout, match="no sample within 0.2 s"):
            next(iter(c.signals(timeout=0.2)))
        with pytest.raises(ClientTimeout, match="not true within 0.2 s"):
            c.wait_for(lambda a: True, timeout=0.2)
    with pytest.raises(BusFailed, match="nope"):
        Client(interface="nope")
    with pytest.raises(BadParameter, match="can.interface"):
        Client({"channel": "x"})
    # two drives, no controller: an injection must name its axis; the one named gets it
    start_drive(procs, tmp_path, channel, {"drive": {"allow_fault_injection": False}}, name="d1")[1].close()
    start_drive(procs, tmp_path, channel, name="d2", node_id=2)[1].close()
    with can.Bus(interface="localbus", channel=channel) as tap, Client(channel=channel) as c:
        with pytest.raises(BadParameter, match=r"several drives on the bus \(1, 2\): name one"):
            c.inject("abrupt")
        with pytest.raises(BadParameter, match="gain.g: 99.0 is out of range"):
            c.inject("gain", node=2, g=99.0)
        with pytest.raises(Refused, match="refused by the drive .allow_fault_injection is false"):
            c.inject("abrupt", node=1)
        assert c.inject("abrupt", node=2, magnitude_rpm=10.0) == 2
        st = c.status()
        assert sorted(st) == [1, 2] and st[2].counters.drive_refused_inject == 0
        assert st[1].counters.drive_refused_inject == 1
        # on the bus: the refused drive's request and the accepted one, not the bad one
        inject = []
        end = time.monotonic() + 0.5  # the tap's queue: everything since it opened
        while time.monotonic() < end and (m := tap.recv(0.1)) is not None:
            if m.arbitration_id & 0x7E0 == 0x300:
                inject.append(m.arbitration_id)
        assert sorted(set(inject)) == [0x301, 0x302] and inject.count(0x302) == 2  # header + magnitude


def test_the_client_leaves_the_bus_on_exit_even_after_an_error(bus_env, channel):
    before = set()
    with Client(channel=channel) as c:
        chan = bus_env / channel
        before = {p.name for p in chan.iterdir()}
        thread = c._s._thread
        with pytest.raises(NoAnswer):
            with Client(channel=channel) as c2:
                inner = c2._s._thread
                c2.status(listen=0.1)
        assert not inner.is_alive()
        assert {p.name for p in chan.iterdir()} == before  # c2's socket is gone
    assert not thread.is_alive()


@pytest.mark.parametrize("example", ["ramp_inject_csv.py", "status_async.py"])
def test_the_documented_examples_run_against_the_stack(stack, channel, tmp_path, example):
    out = tmp_path / "signals.csv"
    r = subprocess.run([sys.executable, str(ROOT / "docs/examples" / example), "--channel", channel,
                        *(["--out", str(out)] if example == "ramp_inject_csv.py" else [])],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    if example == "status_async.py":
        assert "node 1 controller: RUNNING" in r.stdout and "node 1 drive: ENABLED" in r.stdout
        n = int(r.stdout.split("axis 1: ")[1].split()[0])
        assert n >= 450, r.stdout  # a second of a 500 Hz loop
        return
    rows = list(csv.DictReader(out.open()))
    assert rows and {"ESTIMATED", "SENSOR"} <= {row["mode"] for row in rows}
    assert max(float(row["w_ref_rpm"] or 0) for row in rows) == pytest.approx(200.0, abs=0.01)
    # the detector's promise (docs: the paper's two samples): on the estimate within 2 samples
    k = int(r.stdout.split("on the estimate ")[1].split()[0])
    assert 0 <= k <= 2, r.stdout
