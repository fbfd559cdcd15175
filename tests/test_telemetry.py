"""Telemetry off the real-time path: the shared-memory ring, recordings read back with
rerun.chunk.RrdReader, a dead viewer, and the web viewer checked in headless Chromium."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from smofc_daemon.telemetry.ring import FIELDS, RingReader, RingWriter
from tests.support.common import ROOT, SMOFC, _alive, run_cli, wait_for, write_config
from tests.support.rrd import read_rrd
from tests.support.stack import RUNNING, start_drive, wait_running



def row(k: float) -> tuple:
    return tuple(float(k) if f == "k" else float(k) * 0.5 for f in FIELDS)


# ---------------------------------------------------------------- the ring
def test_ring_delivers_in_order_and_counts_nothing_lost(tmp_path):
    w = RingWriter(tmp_path / "r", capacity=1024)
    r = RingReader(tmp_path / "r")
    for k in range(1000):
        w.push(*row(k))
    got = r.read()
    assert list(got["k"]) == list(range(1000)) and np.all(got["t"] == got["k"] * 0.5)
    assert r.dropped == 0 and w.dropped == 0 and w.consumed == 1000
    assert len(r.read()) == 0  # nothing twice


def test_a_head_read_behind_the_tail_delivers_nothing_twice(tmp_path):
    """A soak once recorded 25,000 samples twice: a read saw the head behind the reader's
    tail, took it as the new tail, and the next read started over. Written here as the
    header would look to such a read."""
    import struct

    w = RingWriter(tmp_path / "r", capacity=1024)
    r = RingReader(tmp_path / "r")
    for k in range(500):
        w.push(*row(k))
    assert len(r.read()) == 500
    struct.pack_into("<Q", w._mm, 24, 3)  # head, as the bad read saw it
    assert len(r.read()) == 0
    for k in range(500, 600):
        w.push(*row(k))  # the producer's next push writes its true head again
    got = r.read()
    assert list(got["k"]) == list(range(500, 600))  # not 3..599 again
    assert r.head_regressions == 1


def test_ring_drops_oldest_first_when_the_reader_is_slow_and_says_how_many(tmp_path):
    w = RingWriter(tmp_path / "r", capacity=1024)
    r = RingReader(tmp_path / "r")
    for k in range(5000):  # the producer never waits
        w.push(*row(k))
    got = r.read()
    assert list(got["k"]) == list(range(5000 - 1024, 5000))  # the newest capacity's worth
    assert r.dropped == 5000 - 1024 and w.dropped == 5000 - 1024  # published to the producer


def test_ring_discards_slots_overwritten_while_it_copied(tmp_path):
    """A torn sample is never delivered: the reader re-reads head after its copy."""
    w = RingWriter(tmp_path / "r", capacity=1024)
    for k in range(1000):
        w.push(*row(k))

    class Racing(RingReader):
        calls = 0

        @property
        def head(self):
            Racing.calls += 1
            if Racing.calls == 2:  # during the copy the producer wrote 300 more
                for k in range(1000, 1300):
                    w.push(*row(k))
            return super().head

    r = Racing(tmp_path / "r")
    got = r.read()
    # slots of samples 0..275 were rewritten by 1024..1299 while we copied: dropped
    assert got["k"][0] == 1300 - 1024 and got["k"][-1] == 999 and r.dropped == 1300 - 1024
    assert list(r.read()["k"]) == list(range(1000, 1300))


def test_ring_file_is_private(tmp_path):
    w = RingWriter(tmp_path / "r", capacity=1024)
    assert os.stat(w.path).st_mode & 0o777 == 0o600


# ----------------------------------------------------------- recordings
def test_sim_writes_the_same_streams(tmp_path):
    rrd = tmp_path / "sim.rrd"
    r = run_cli(["sim", "abrupt", "--duration", "12", "--out", str(tmp_path / "o"),
                 "--rerun", f"save={rrd}"])
    assert r.returncode == 0, r.stderr
    rows, t_max = read_rrd(rrd)
    n = round(12 / 0.002)
    for e in ("/speed/ref", "/speed/measured", "/speed/estimate", "/speed/true", "/residual/residual",
              "/residual/threshold", "/mode/feedback", "/current/i", "/voltage/V", "/sliding/sigma_w"):
        assert rows[e] == n, (e, rows[e])
    assert rows["/events"] == 1  # the one detection of the abrupt fault
    assert abs(t_max["/speed/ref"] - (n - 1) * 0.002) < 1e-6


def start_daemon_with(procs, tmp_path, channel, telemetry: dict, extra=None, name="daemon"):
    cfg = {"can": {"interface": "localbus", "channel": channel}, "telemetry": telemetry}
    for k, v in (extra or {}).items():
        cfg[k] = v
    path = write_config(tmp_path, f"{name}.yaml", cfg)
    tj = tmp_path / f"{name}-timing.json"
    p = procs.start(SMOFC + ["run", "--config", str(path), "--stats-json", str(tj)], name=name)
    p.timing_json = tj
    return p


def child_pids(procs, p, want=("telemetry",), timeout=30.0) -> dict:
    """The telemetry process (and the Rerun server) the daemon started, from its log;
    registered so that teardown stops them too."""
    pat = {"telemetry": re.compile(r"telemetry process (\d+)"), "server": re.compile(r"Rerun server pid (\d+)")}
    found: dict = {}

    def look():
        text = Path(p.log_path).read_text(errors="replace")
        for k, rx in pat.items():
            m = rx.search(text)
            if m and k not in found:
                found[k] = int(m.group(1))
                procs.pids.append(found[k])
        return all(k in found for k in want)

    wait_for(look, timeout, 0.1)
    return found


def stack_with(procs, tmp_path, channel, telemetry: dict, want=("telemetry",), extra=None):
    """Drive + daemon with ``telemetry``, RUNNING; returns (node, daemon, child pids).
    Use the node in a ``with`` block (it is closed at its end)."""
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon_with(procs, tmp_path, channel, telemetry, extra=extra)
    kids = child_pids(procs, daemon, want=want)
    assert all(k in kids for k in want), kids
    wait_running(node, daemon)
    return node, daemon, kids


def test_recording_survives_a_crash_of_the_daemon(bus_env, channel, procs, tmp_path):
    """kill -9 of the loop: the telemetry process notices, reads the ring to its end,
    flushes and exits; the file is readable and holds every sample the loop wrote: up to
    the last SYNC this test heard before the kill, less the two periods a kill can cut
    (the tick in flight, and its push after the SYNC went out)."""
    rrd = tmp_path / "crash.rrd"
    node, daemon, kids = stack_with(procs, tmp_path, channel, {"rerun": f"save={rrd}"})
    with node:
        node.pump(time.monotonic() + 5.0)
        last_sync = node.seen["SYNC"][-1][1]["counter"]
        first_sync = node.seen["SYNC"][0][1]["counter"]
        os.kill(daemon.pid, signal.SIGKILL)
        daemon.wait(5)
    assert wait_for(lambda: not _alive(kids["telemetry"]), 20.0, 0.1), "telemetry did not exit after the crash"
    rows, t_max = read_rrd(rrd)
    assert last_sync > first_sync  # no 16-bit wrap in a 10 s run
    # the last tick the test heard was k = last_sync (t = k * 2 ms), before the kill
    assert t_max["/speed/estimate"] >= (last_sync - 2) * 0.002 - 1e-9, (t_max["/speed/estimate"], last_sync)


def _inet_sockets(pid: int) -> set[int]:
    """The TCP sockets (inodes) the process ``pid`` itself holds open."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    tcp = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        tcp |= {int(ln.split()[9]) for ln in lines}
    return inodes & tcp


def test_a_dead_viewer_costs_the_loop_nothing_and_is_reported_once(bus_env, channel, procs, tmp_path):
    """The loop does not notice (docs: Live view): it holds no connection to the viewer
    (only its telemetry process does; the loop writes to shared memory), and after the
    viewer is killed every tick the loop runs is whole: each SYNC it sends is followed
    by its CTRL_STATUS for the same counter, and it stays RUNNING. What the viewer costs
    in time is the benchmark's (scripts/bench/rerun_overhead.py)."""
    node, daemon, kids = stack_with(procs, tmp_path, channel, {"rerun": "serve"}, want=("telemetry", "server"))
    with node:
        assert _inet_sockets(kids["telemetry"]), "the telemetry process should hold the viewer's connection"
        assert not _inet_sockets(daemon.pid), "the loop's process holds a TCP connection"
        os.killpg(kids["server"], signal.SIGKILL)  # the viewer/server goes away mid-run
        node.seen.clear()
        node.pump(time.monotonic() + 4.0)
        syncs = [v["counter"] for _, v in node.seen["SYNC"]]
        status = {v["counter"] for _, v in node.seen["CTRL_STATUS"]}
        states = {v["state"] for _, v in node.seen["CTRL_HEARTBEAT"]}
        assert not _inet_sockets(daemon.pid)
    assert len(syncs) > 100 and states == {RUNNING}
    # the last SYNC's status may still be on its way when the tap stopped listening
    unanswered = [c for c in syncs[:-1] if c not in status]
    assert not unanswered, unanswered[:10]
    assert procs.stop(daemon) == 0
    log = Path(daemon.log_path).read_text()
    assert log.count("the Rerun viewer/server is gone") == 1, log[-3000:]
    summary = json.loads(daemon.timing_json.read_text())
    assert summary["telemetry"]["dropped"] > 0  # counted, not silently lost
    assert log.count("samples are being dropped") == 1


def test_an_absent_viewer_is_reported_once_and_its_samples_counted(bus_env, channel, procs, tmp_path):
    """connect= to a port nobody listens on: the stack runs as without telemetry."""
    node, daemon, kids = stack_with(procs, tmp_path, channel, {"rerun": "connect=rerun+http://127.0.0.1:9/proxy"})
    with node:
        node.seen.clear()
        node.pump(time.monotonic() + 2.0)
        states = {v["state"] for _, v in node.seen["CTRL_HEARTBEAT"]}
    assert states == {RUNNING}
    assert procs.stop(daemon) == 0
    log = Path(daemon.log_path).read_text()
    assert log.count("the Rerun viewer/server is gone") == 1, log[-3000:]
    assert json.loads(daemon.timing_json.read_text())["telemetry"]["dropped"] > 0


def test_a_flush_that_times_out_is_reported_not_raised():
    """CI-like load found it: rerun-sdk raises RuntimeError when a flush times out, and the
    telemetry process (SCHED_IDLE, starved by a saturated machine) died of it mid-run,
    leaving its unread samples to be counted as dropped. A hung receiver here (a TCP
    listener that never speaks gRPC) makes every flush time out: the sink says False
    within its timeout and stays usable."""
    import socket

    from smofc_daemon.telemetry.rerun_sink import RerunSink, Spec

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    try:
        sink = RerunSink(Spec.parse(f"connect=rerun+http://127.0.0.1:{srv.getsockname()[1]}/proxy"))
        n = 1000
        cols = {"t": np.arange(n) * 0.002, "wall": time.time() + np.arange(n) * 0.002, "w_ref": np.zeros(n)}
        sink.send(cols)
        assert sink.flush(0.3) is False
        sink.send(cols)  # still usable
        assert sink.flush(0.3) is False
    finally:
        srv.close()


def test_serve_binds_only_loopback(bus_env, channel, procs, tmp_path):
    daemon = start_daemon_with(procs, tmp_path, channel, {"rerun": "serve"})
    kids = child_pids(procs, daemon, want=("telemetry", "server"))
    assert "server" in kids
    def group(ln):  # the rerun script runs the viewer binary as its child, in its session
        m = re.search(r"pid=(\d+),", ln)
        try:
            return m is not None and os.getpgid(int(m.group(1))) == kids["server"]
        except ProcessLookupError:
            return False

    out = subprocess.run(["ss", "-Htlnp"], capture_output=True, text=True).stdout
    mine = [ln for ln in out.splitlines() if group(ln)]
    assert {ln.split()[3] for ln in mine} == {"127.0.0.1:9876", "127.0.0.1:9090"}, out


def test_serve_on_a_taken_port_says_so_and_the_loop_runs_without_it(bus_env, channel, procs, tmp_path):
    import socket

    with socket.socket() as squatter:
        squatter.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        squatter.bind(("127.0.0.1", 9876))
        squatter.listen(1)
        daemon = start_daemon_with(procs, tmp_path, channel, {"rerun": "serve"})
        assert wait_for(lambda: "running without it" in Path(daemon.log_path).read_text(), 30.0, 0.1)
        log = Path(daemon.log_path).read_text()
        assert "127.0.0.1:9876 is already in use" in log and "Traceback" not in log, log
        time.sleep(0.5)
        assert daemon.poll() is None  # the loop runs on
    assert procs.stop(daemon) == 0


@pytest.mark.parametrize("idle", [True, False])
def test_the_telemetry_process_never_competes_with_the_loop_unless_told(bus_env, channel, procs, tmp_path, idle):
    daemon = start_daemon_with(procs, tmp_path, channel, {"rerun": f"save={tmp_path / 'x.rrd'}", "sched_idle": idle})
    kids = child_pids(procs, daemon)
    assert wait_for(lambda: "telemetry: save=" in Path(daemon.log_path).read_text(), 30.0, 0.1)
    assert os.sched_getscheduler(kids["telemetry"]) == (os.SCHED_IDLE if idle else os.SCHED_OTHER)
    if not idle:
        assert os.getpriority(os.PRIO_PROCESS, kids["telemetry"]) == 10
    assert procs.stop(daemon) == 0


def test_sigterm_while_the_telemetry_process_starts_is_a_clean_exit(bus_env, channel, procs, tmp_path):
    daemon = start_daemon_with(procs, tmp_path, channel, {"rerun": f"save={tmp_path / 'x.rrd'}"})
    child_pids(procs, daemon)  # the telemetry process exists; the daemon waits for it to be ready
    assert procs.stop(daemon) == 0
    assert "stopped: last command 0 V" in Path(daemon.log_path).read_text()


def test_bad_rerun_spec_is_one_line_exit_2(tmp_path):
    r = run_cli(["run", "--rerun", "upload"])
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--rerun: 'upload' is not allowed" in r.stderr
    path = write_config(tmp_path, "bad.yaml", {"telemetry": {"rerun": "save"}})
    r = run_cli(["run", "--config", str(path)])
    assert r.returncode == 2 and "telemetry.rerun: 'save': save needs a file" in r.stderr, r.stderr


# ------------------------------------------------------- the web viewer
BROWSER_DIR = ROOT / "tests" / "browser"
VIEWER_URL = "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl"


def test_the_web_viewer_shows_speed_and_residual(bus_env, channel, procs, tmp_path):
    """As a user sees it: --rerun serve, the web viewer in headless Chromium (software
    GL), a screenshot under the test's output, and the speed and residual panels' series
    drawn: the pixels of each series' own colour (the blueprint's STYLE: the true speed,
    the residual, the threshold; no other series has them). A line draws about its
    panel's width in pixels whatever its amplitude and wherever autoscaling puts it; a
    legend swatch alone is ~50, a panel without data has none. The viewer renders in
    software tens of seconds behind the stream (36 s measured): it is given up to 150 s
    to draw them, screenshots 5 s apart. (The first form of this check counted coloured
    pixels in fixed bands of the page after 20 s: what it counted was how far the viewer
    had got, 0.16 s of the run in one case, before the loop was even RUNNING.)"""
    from smofc_daemon.telemetry.rerun_sink import STYLE

    assert shutil.which("node") and (BROWSER_DIR / "node_modules" / "playwright-core").is_dir(), \
        "scripts/test.sh installs node's playwright-core in tests/browser"
    assert Path(os.environ.get("CHROMIUM", "/usr/bin/chromium")).exists(), "scripts/test.sh installs Debian chromium"
    node, daemon, kids = stack_with(procs, tmp_path, channel, {"rerun": "serve"}, want=("telemetry", "server"),
                                    extra={"loop": {"missing_limit": 10, "auto_recover": True}})
    node.close()
    shot = tmp_path / "viewer.png"
    series = {k: STYLE[k][1] for k in ("speed/true", "residual/residual", "residual/threshold")}
    # SCHED_IDLE: software rendering takes all the CPU it gets; the loop comes first
    # 300: six legend swatches; a line across a quarter of a 1,240-pixel panel at 1.5 px
    br = subprocess.Popen(["node", str(BROWSER_DIR / "check_viewer.js"), VIEWER_URL, str(shot), "150",
                           json.dumps(series), "300"],
                          cwd=BROWSER_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0)))
    procs.procs.append(br)
    out, err = br.communicate(timeout=300)
    assert br.returncode == 0, err
    assert shot.stat().st_size > 10000
    res = json.loads(out.strip().splitlines()[-1])
    drawn = res["colours"]
    assert all(n > 300 for n in drawn.values()), (drawn, res["waited_s"])
