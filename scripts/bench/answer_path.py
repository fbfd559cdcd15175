"""The cost of each step of one tick's exchange, in one process, warm (JSON).

A drive node (``DriveShell`` around ``DriveNode``) and a controller (``Daemon``) on one local
bus in this process, stepped by hand through 5,000 ticks at 500 Hz: the SYNC sent, the
drive's read of it, its answer (``handle_frame``) and the send, its bookkeeping, the
daemon's per-frame work, its commands, the drive's command and latch. Each step's p50 and
p90 in microseconds, beside the bare system calls the steps make (a SEQPACKET send and
recv, an empty ``epoll``, an empty ``recv``'s exception), so the Python around them shows.

Nothing here is woken or switched: in the real stack each of these runs on a CPU that another
process just left (or that had halted), 2-3x slower; ``floor.py`` measures that whole. The
core in use is the process's (``SMOFC_CORE``).

Usage: python scripts/bench/answer_path.py [--ticks 5000] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def _q(xs: list[int]) -> dict:
    xs = sorted(xs)
    return {"p50_us": round(statistics.median(xs) / 1e3, 2), "p90_us": round(xs[int(0.9 * len(xs))] / 1e3, 2)}


def syscalls(n: int = 20000) -> dict:
    """The bare calls, each n times, as us per call."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    ep = select.epoll()
    ep.register(b.fileno(), select.EPOLLIN)
    rec = bytes(22)
    ns = time.perf_counter_ns

    def each(fn) -> float:
        for _ in range(500):
            fn()
        t0 = ns()
        for _ in range(n):
            fn()
        return round((ns() - t0) / n / 1e3, 2)

    def empty_recv() -> None:
        try:
            b.recv(200, socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass

    out = {"send+recv, one record": each(lambda: (a.send(rec, socket.MSG_DONTWAIT), b.recv(200))),
           "epoll.poll(0), nothing ready": each(lambda: ep.poll(0)),
           "recv on an empty link (the exception)": each(empty_recv)}
    a.close()
    b.close()
    ep.close()
    return out


def steps(ticks: int) -> dict:
    os.environ["SMOFC_BUS_DIR"] = tempfile.mkdtemp(prefix="smofc-answer-path-")
    import can

    from hw.config import DriveConfig
    from hw.drive import DriveNode
    from hw.drive_shell import DriveShell
    from smofc_daemon.daemon.config import DaemonConfig
    from smofc_daemon.daemon.loop import Daemon, can_filters
    from smofc_daemon.daemon.supervision import RUNNING

    dcfg = DriveConfig()
    node = DriveNode(dcfg)
    dbus = can.Bus(interface="localbus", channel="path", can_filters=node.codec.can_filters())
    rcfg = DaemonConfig()
    rbus = can.Bus(interface="localbus", channel="path", can_filters=can_filters(rcfg))
    shell = DriveShell(dcfg, dbus, node=node)
    daemon = Daemon(rcfg, rbus)
    try:
        time.sleep(0.05)
        dbus.maintain()
        rbus.maintain()
        axes, io, rio = daemon.axes, shell.io, daemon.io
        ns = time.perf_counter_ns
        rows: dict[str, list[int]] = {}

        def rec(key: str, t0: int) -> None:
            rows.setdefault(key, []).append(ns() - t0)

        period = 2_000_000
        running = 0
        start = time.monotonic_ns()
        for k in range(ticks):
            f, d = axes.begin(k)
            t = ns()
            rio.send(f, d)
            rec("daemon: SYNC sent", t)
            t = ns()
            fr = io.recv(0.002)
            rec("drive: SYNC read (epoll, recv, parse)", t)
            t_bus = time.monotonic() - shell._t0
            t = ns()
            out = node.handle_frame(fr[1], fr[3], fr[2], t_bus)
            rec("drive: the answers (handle_frame)", t)
            t = ns()
            io.send_many(out)
            rec("drive: the answers sent (one record)", t)
            t = ns()
            node.finish_sync()
            rec("drive: the SYNC's bookkeeping", t)
            t = ns()
            io.recv(0.0)
            rec("drive: a look at an empty bus", t)
            while True:
                fr = rio.recv(0.002)
                t = ns()
                done = axes.on_frame(fr[1], fr[3], fr[2], time.monotonic_ns())
                rec("daemon: one answer frame (on_frame)", t)
                if done:
                    break
            t = ns()
            cmds = axes.end(k, time.monotonic_ns(), False)
            rec("daemon: the command (end: supervision, core)", t)
            running += daemon.node.state == RUNNING
            t = ns()
            for f, d in cmds:
                rio.send(f, d)
            rec("daemon: the command sent", t)
            t = ns()
            for f, d in axes.after(k, 0.0003):
                rio.send(f, d)
            rec("daemon: status frames and the core's update", t)
            t = ns()
            fr = io.recv(0.002)
            rec("drive: the command read", t)
            t = ns()
            node.handle_frame(fr[1], fr[3], fr[2], time.monotonic() - shell._t0)
            rec("drive: the command applied", t)
            now = time.monotonic() - shell._t0
            t = ns()
            node.advance_idle(now)
            rec("drive: the next sample latched", t)
            t = ns()
            shell.housekeeping(now)  # its heartbeat puts the controller in RUNNING
            rec("drive: housekeeping (heartbeat, watchdog)", t)
            t = ns()
            daemon.housekeeping(time.monotonic_ns())
            rec("daemon: housekeeping", t)
            while time.monotonic_ns() < start + (k + 1) * period:
                pass  # real time: the drive's clock locks to the SYNCs
        skip = min(500, ticks // 10)
        out = {key: _q(v[skip:]) for key, v in rows.items()}
        out["latched_share"] = round(node.counters.latched / max(node.counters.syncs, 1), 4)
        # the share of ticks the controller ran its core (RUNNING), and the states at the end
        out["running_share"] = round(running / ticks, 4)
        out["controller_state_at_end"] = "RUNNING" if daemon.node.state == RUNNING else str(daemon.node.state)
        out["drive_state_at_end"] = node.stats()["state"]
        return out
    finally:
        dbus.shutdown()
        rbus.shutdown()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--out")
    a = ap.parse_args()
    from smofc_common import compiled

    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "core": compiled.active(), "ticks": a.ticks,
           "syscalls_us": syscalls(), "steps": steps(a.ticks)}
    text = json.dumps(out, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
