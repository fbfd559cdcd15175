"""The floor of the controller's exchange next to the stack, in one run (JSON).

"The exchange" is one tick of the loop stripped bare: two processes on one AF_UNIX
SOCK_SEQPACKET socketpair; the master wakes at absolute deadlines, sends SYNC(k), waits
up to the collect window for two answer records carrying k, then sends a command; the
other process blocks in recv and answers each SYNC at once. Measured three ways in one
run, in this order: bare Python (socket, struct, select; no python-can, no cantools, no
model), C (``floor_exchange.c``, compiled here with gcc, installed from Debian if
missing), the stack with its default configs (``smofc drive`` + ``smofc run`` with no
--config, a private bus directory), then bare Python and C again. The floor runs at the
stack's default nice value (realtime.nice of both), so the two see the same scheduler.

Reported for each: ticks, missed windows (the stack: missed samples), overruns, wake-up
and SYNC -> answers p50/p99/p99.9 (a missing answer counts as the whole window); for the
stack also SAFE_STOPs, the longest WAIT_DRIVE and the state transitions; then the ratios
stack / bare-Python floor (the mean of its two runs, which bracket the stack's in time;
each run's ratio and C's are listed too) and the loop's targets against the floor.

``--neighbour bursty|busy|idle-spin --procs N`` runs ``noisy_neighbour.py`` for the whole run,
so the floor and the stack see the same neighbour (``idle-spin --procs 2``: the CPUs never
halt, what the idle wake-ups cost both).

Usage: python scripts/bench/floor.py [--stack-seconds 60] [--floor-seconds 60] [--c-seconds 20]
           [--period-us 2000] [--neighbour bursty --procs 1] [--axes 1,2,4,8] [--out FILE.json]

``--fifo MASTER,DRIVE``: SCHED_FIFO at these priorities for both, the floor's master and
answerers and the stack's daemon and drives (``realtime.priority``), as the systemd units
run them (``configs/systemd``: 80 and 70); without it the floor takes the stack's default
``realtime.priority`` of each (0: normal scheduling at the default nice).

``--axes N[,N...]``: N answerers in the bare floor (a socketpair each: one send per
receiver, as the local bus fans a frame out), N ``smofc drive --node i`` and ``axes:`` nodes
1..N in the stack; SYNC -> answers is then SYNC -> every axis's answers, a missed window
one in which any axis lacks its samples (the stack: its worst axis's missed samples).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SMOFC = [sys.executable, "-m", "smofc.cli"]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from benchout import build_c  # noqa: E402
from smofc_common.procs import terminate  # noqa: E402

#: localbus record layout (time, arbitration id, flags, length) + data: the same bytes the
#: stack moves, so the floor is not flattered by smaller records
WIRE = struct.Struct("<dIBB")
SYNC_ID, ENC_ID, CUR_ID, CMD_ID, STOP_ID = 0x80, 0x181, 0x1A1, 0x101, 0x7FF  # node 1's (addressing.py)
#: the stack's loop.missing_limit and the drive's cmd_timeout_s (us), the period (us): read
#: from their defaults and the arguments in main()
MISSING_LIMIT = [3]
CMD_TIMEOUT_US = [20000.0]
PERIOD_US = [2000]


def _ctxt(pid: int) -> tuple[int, int, float]:
    """(voluntary, involuntary) context switches of ``pid`` so far (each voluntary one is
    a sleep, i.e. a wake-up to come) and its CPU time, s."""
    v = n = 0
    cpu = 0.0
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime
    except (OSError, IndexError, ValueError):
        pass
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("voluntary_ctxt_switches"):
                    v = int(line.split()[1])
                elif line.startswith("nonvoluntary_ctxt_switches"):
                    n = int(line.split()[1])
    except OSError:
        pass
    return v, n, cpu


def _per_tick(before: tuple, after: tuple, ticks: int) -> dict:
    return {"wakeups_per_tick": round((after[0] - before[0]) / ticks, 3) if ticks else None,
            "preempted_per_tick": round((after[1] - before[1]) / ticks, 4) if ticks else None,
            "cpu_us_per_tick": round((after[2] - before[2]) / ticks * 1e6, 1) if ticks else None}


def _pct(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    return round(s[min(len(s) - 1, int(q * len(s)))], 1)


def _dist(xs: list[float]) -> dict:
    return {"n": len(xs), "p50_us": _pct(xs, 0.5), "p99_us": _pct(xs, 0.99), "p999_us": _pct(xs, 0.999),
            "max_us": round(max(xs), 1) if xs else None}


def _summary(rows: list[tuple], kind: str) -> dict:
    """rows: (k, wake_us, answers_us, got, overrun, cmd_us, exec_us) per tick run."""
    n = len(rows)
    missed = sum(1 for r in rows if r[3] < 2)
    over = sum(r[4] for r in rows)
    # What would have stopped the stack's motor, so that the floor says how often the
    # machine alone would have: a run of missing_limit (3) missed windows (the daemon's
    # samples_missing), or commands further apart than the drive's watchdog (cmd_timeout_s,
    # 20 ms: the drive latches, the daemon sees drive_latched)
    longest = run = stops = watchdog = 0
    t_prev = None
    for r in rows:
        run = run + 1 if r[3] < 2 else 0
        longest = max(longest, run)
        stops += run == MISSING_LIMIT[0]
        t_cmd = r[0] * PERIOD_US[0] + r[1] + r[5]  # the command's time from the start, us
        if t_prev is not None and t_cmd - t_prev > CMD_TIMEOUT_US[0]:
            watchdog += 1
        t_prev = t_cmd
    return {"kind": kind, "ticks": n, "missed": missed, "missed_rate": round(missed / n, 5) if n else None,
            "longest_missed_run": longest, "would_safe_stop": stops + watchdog,
            "would_safe_stop_by": {"samples_missing": stops, "drive_watchdog": watchdog},
            "overruns": over, "overrun_rate": round(over / n, 5) if n else None,
            "wake": _dist([r[1] for r in rows]), "sync_to_answers": _dist([r[2] for r in rows]),
            "sync_to_cmd": _dist([r[5] for r in rows]), "exec": _dist([r[6] for r in rows])}


# ------------------------------------------------------------------ bare Python
def _py_drive(s: socket.socket, node: int = 1) -> None:
    """Block in recv, answer each SYNC with two records carrying its counter (on ``node``'s IDs)."""
    hdr = WIRE
    ENC_ID, CUR_ID = 0x180 + node, 0x1A0 + node
    while True:
        b = s.recv(80)
        if not b:
            os._exit(0)
        _ts, arb, _fl, _n = hdr.unpack_from(b)
        if arb == SYNC_ID:
            c = b[14:16]
            s.send(hdr.pack(time.time(), ENC_ID, 0, 8) + bytes(6) + c)
            s.send(hdr.pack(time.time(), CUR_ID, 0, 8) + bytes(6) + c)
        elif arb == STOP_ID:
            os._exit(0)


def _fifo(priority: int) -> None:
    """SCHED_FIFO at ``priority`` for this process (0: leave it as it is)."""
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def bare_python(seconds: float, period_us: int, window_us: int, nice: int, axes: int = 1,
                fifo: tuple[int, int] = (0, 0)) -> dict:
    """The bare exchange with ``axes`` answerers: one socketpair each (the local bus fans a
    frame out the same way, one send per receiver); the master sends SYNC to each, waits
    for every answer, then sends each its command. ``fifo``: the master's and the
    answerers' SCHED_FIFO priorities (0: normal scheduling)."""
    ticks = int(seconds * 1e6 / period_us)
    pairs = [socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET) for _ in range(axes)]
    pids = []
    for n, (_a, b) in enumerate(pairs, start=1):
        pid = os.fork()
        if pid == 0:
            for a2, b2 in pairs:
                a2.close()
                if b2 is not b:
                    b2.close()
            try:
                os.setpriority(os.PRIO_PROCESS, 0, nice)
            except OSError:
                pass
            _fifo(fifo[1])
            _py_drive(b, n)
        pids.append(pid)
    socks = [a for a, _b in pairs]
    for _a, b in pairs:
        b.close()
    old = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError:
        pass
    _fifo(fifo[0])
    import gc

    gc.disable()
    period, window = period_us * 1000, window_us * 1000
    mono, hdr, sel = time.monotonic_ns, WIRE, select.select
    want = 2 * axes
    rows = []
    time.sleep(0.2)
    c0 = (_ctxt(os.getpid()), [_ctxt(p) for p in pids])
    deadline = mono() + period
    k = 0
    try:
        while k < ticks:
            d = deadline - mono()
            if d > 0:
                time.sleep(d / 1e9)
            t_wake = mono()
            counter = k & 0xFFFF
            sync = hdr.pack(time.time(), SYNC_ID, 0, 2) + struct.pack("<H", counter)
            for a in socks:
                a.send(sync)
            t_sync = mono()
            end = t_sync + window
            got = 0
            while got < want:
                left = end - mono()
                if left <= 0:
                    break
                ready = sel(socks, (), (), left / 1e9)[0]
                for a in ready:
                    while True:
                        try:
                            r = a.recv(80, socket.MSG_DONTWAIT)
                        except BlockingIOError:
                            break
                        if struct.unpack_from("<H", r, 20)[0] == counter:
                            got += 1
            t_ans = mono()
            t_cmd = mono()
            for n, a in enumerate(socks, start=1):
                a.send(hdr.pack(time.time(), 0x100 + n, 0, 6) + bytes(4) + struct.pack("<H", counter))
            t_end = mono()
            over = t_end > deadline + period
            # got < 2 marks a missed window in _summary: any axis short is a miss
            rows.append((k, (t_wake - deadline) / 1e3, (t_ans - t_sync) / 1e3, 2 if got >= want else 0, int(over),
                         (t_cmd - t_sync) / 1e3, ((t_sync - t_wake) + (t_end - t_ans)) / 1e3))
            if over:
                missed = (t_end - deadline) // period
                k += missed + 1
                deadline += (missed + 1) * period
            else:
                k += 1
                deadline += period
    finally:
        c1 = (_ctxt(os.getpid()), [_ctxt(p) for p in pids])
        for a in socks:
            a.send(hdr.pack(time.time(), STOP_ID, 0, 0))
        for p in pids:
            os.waitpid(p, 0)
        for a in socks:
            a.close()
        gc.enable()
        if fifo[0]:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        try:
            os.setpriority(os.PRIO_PROCESS, 0, old)
        except OSError:
            pass
    out = _summary(rows, "bare_python")
    out["axes"] = axes
    out["master"], out["drive_proc"] = _per_tick(c0[0], c1[0], len(rows)), _per_tick(c0[1][0], c1[1][0], len(rows))
    return out


# ------------------------------------------------------------------------- C
def bare_c(exe: Path, seconds: float, period_us: int, window_us: int, nice: int) -> dict:
    ticks = int(seconds * 1e6 / period_us)
    out = subprocess.run([str(exe), str(ticks), str(period_us), str(window_us), str(nice)], capture_output=True,
                         text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        k, w, ans, got, over, cmd, ex = line.split()
        rows.append((int(k), int(w) / 1e3, int(ans) / 1e3, int(got), int(over), int(cmd) / 1e3, int(ex) / 1e3))
    return _summary(rows, "c")


# --------------------------------------------------------------------- stack
def stack(seconds: float, period_us: int, tmp: Path, tag: str, run_config: dict | None = None,
          drive_config: dict | None = None, axes: int = 1) -> dict:
    """``smofc drive`` + ``smofc run`` with their built-in defaults (a config only where given);
    ``axes`` > 1: that many ``smofc drive --node N`` and ``axes:`` nodes 1..N in the run's config."""
    import yaml

    env = {**os.environ, "SMOFC_BUS_DIR": str(tmp / f"bus-{tag}")}
    tj, sj = tmp / f"timing-{tag}.json", tmp / f"drive-{tag}.json"
    dargs = SMOFC + ["drive", "--stats-json", str(sj)]
    rargs = SMOFC + ["run", "--stats-json", str(tj)]
    if axes > 1:
        run_config = {**(run_config or {}), "axes": [{"node": n} for n in range(1, axes + 1)]}
    if period_us != 2000:
        run_config = {**(run_config or {}), "core": {**(run_config or {}).get("core", {}), "period_s": period_us / 1e6},
                      "loop": {**(run_config or {}).get("loop", {}), "collect_window_s": 0.6 * period_us / 1e6}}
    if drive_config:
        p = tmp / f"drive-{tag}.yaml"
        p.write_text(yaml.safe_dump(drive_config))
        dargs += ["--config", str(p)]
    if run_config:
        p = tmp / f"run-{tag}.yaml"
        p.write_text(yaml.safe_dump(run_config))
        rargs += ["--config", str(p)]
    dlog, rlog = open(tmp / f"drive-{tag}.log", "wb"), open(tmp / f"run-{tag}.log", "wb")
    d = subprocess.Popen(dargs, env=env, cwd=ROOT, stdout=dlog, stderr=subprocess.STDOUT)
    others = [subprocess.Popen(SMOFC + ["drive", "--node", str(n), "--stats-json", str(tmp / f"drive-{tag}-{n}.json")]
                               + dargs[len(SMOFC) + 3:], env=env, cwd=ROOT, stdout=dlog, stderr=subprocess.STDOUT)
              for n in range(2, axes + 1)]
    r = None
    try:
        time.sleep(1.5)
        r = subprocess.Popen(rargs, env=env, cwd=ROOT, stdout=rlog, stderr=subprocess.STDOUT)
        time.sleep(2.0)  # past start-up
        c0 = (_ctxt(r.pid), _ctxt(d.pid), time.monotonic())
        time.sleep(max(seconds - 2.0, 0.0))
        c1 = (_ctxt(r.pid), _ctxt(d.pid), time.monotonic())
    finally:
        for p in (r, d, *others):
            terminate(p, 30)
    data = json.loads(tj.read_text())
    tm = data["timing"]
    n = data["ticks"]
    # the worst axis: a tick is missed when any axis lacks its samples
    c = max((a["counters"] for a in data.get("axes", [data])), key=lambda c: c["missed_samples"])
    sv = data.get("supervision", {})
    ticks_between = round((c1[2] - c0[2]) / (period_us * 1e-6))  # periods between the two readings
    return {"kind": "stack", "axes": axes, "ticks": n, "missed": c["missed_samples"],
            "master": _per_tick(c0[0], c1[0], ticks_between), "drive_proc": _per_tick(c0[1], c1[1], ticks_between),
            "missed_rate": round(c["missed_samples"] / n, 5) if n else None,
            "overruns": tm["overruns"], "overrun_rate": round(tm["overruns"] / n, 5) if n else None,
            "overruns_exec": tm["overruns_exec"], "missed_cycles": tm["missed_cycles"],
            "wake": tm["wake"], "sync_to_answers": tm["read"], "exec": tm["exec"], "update": tm["update"],
            "write": tm["write"], "sync_to_cmd": tm["sync_to_cmd"],
            "safe_stops": sv.get("safe_stops"), "wait_drive_max_s": sv.get("wait_drive_max_s"),
            "transitions": sv.get("transitions"), "codec_errors": data.get("codec_errors"),
            "drive": _drive_summary(sj)}


def _drive_summary(path: Path) -> dict | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return {k: d.get(k) for k in ("timing", "watchdog_trips", "counters", "codec_errors") if k in d}


def _ratio(a, b):
    return round(a / b, 2) if a is not None and b else None


def compare(st: dict, floors: list[dict], cs: list[dict]) -> dict:
    """Stack against the bare-Python floor, the mean of its runs before and after the
    stack's (the targets); against each run and against C for reference."""
    def mean(xs):
        return round(sum(xs) / len(xs), 5)

    fl = {"missed_rate": mean([f["missed_rate"] for f in floors]),
          "p50_us": mean([f["sync_to_answers"]["p50_us"] for f in floors]),
          "p99_us": mean([f["sync_to_answers"]["p99_us"] for f in floors])}
    miss_limit = max(0.005, 3 * fl["missed_rate"])
    r = {"floor_bare_python": fl,
         "ratio_sync_to_answers_p50": _ratio(st["sync_to_answers"]["p50_us"], fl["p50_us"]),
         "ratio_sync_to_answers_p99": _ratio(st["sync_to_answers"]["p99_us"], fl["p99_us"]),
         "ratio_missed": _ratio(st["missed_rate"], fl["missed_rate"]),
         "missed_limit": round(miss_limit, 5),
         "per_floor_run": [{"p50": _ratio(st["sync_to_answers"]["p50_us"], f["sync_to_answers"]["p50_us"]),
                            "p99": _ratio(st["sync_to_answers"]["p99_us"], f["sync_to_answers"]["p99_us"])}
                           for f in floors],
         "vs_c": [{"p50": _ratio(st["sync_to_answers"]["p50_us"], c["sync_to_answers"]["p50_us"]),
                   "p99": _ratio(st["sync_to_answers"]["p99_us"], c["sync_to_answers"]["p99_us"])} for c in cs]}
    flw = {"wake_p99_us": mean([f["wake"]["p99_us"] for f in floors]),
           "sync_to_cmd_p99_us": mean([f["sync_to_cmd"]["p99_us"] for f in floors]),
           "exec_p99_us": mean([f["exec"]["p99_us"] for f in floors])}
    r["floor_bare_python"].update(flw)
    r["ratio_wake_p99"] = _ratio(st["wake"]["p99_us"], flw["wake_p99_us"])
    r["ratio_sync_to_cmd_p99"] = _ratio(st["sync_to_cmd"]["p99_us"], flw["sync_to_cmd_p99_us"])
    r["ratio_exec_p99"] = _ratio(st["exec"]["p99_us"], flw["exec_p99_us"])
    #: the targets against the floor: wake-up p99 and SYNC -> command
    #: p99 within 2x the floor's, our own execution (the tick without its waits) within
    #: 2x plus the control core's own p99 (the floor computes nothing), no overrun of our
    #: own (execution alone beyond a period)
    r["issue4"] = {
        "wake_p99_le_2x": r["ratio_wake_p99"] is not None and r["ratio_wake_p99"] <= 2.0,
        "sync_to_cmd_p99_le_2x": r["ratio_sync_to_cmd_p99"] is not None and r["ratio_sync_to_cmd_p99"] <= 2.0,
        "exec_p99_le_2x_plus_core": st["exec"]["p99_us"] <= 2 * flw["exec_p99_us"] + st["update"]["p99_us"],
        "no_own_overrun": st["overruns_exec"] == 0,
    }
    r["met"] = {
        "missed": st["missed_rate"] <= miss_limit,
        "no_safe_stop": st["safe_stops"] == 0,
        "wait_drive_le_1s": st["wait_drive_max_s"] is not None and st["wait_drive_max_s"] <= 1.0,
        "sync_to_answers_p50_le_2x": r["ratio_sync_to_answers_p50"] is not None
        and r["ratio_sync_to_answers_p50"] <= 2.0,
        "sync_to_answers_p99_le_2x": r["ratio_sync_to_answers_p99"] is not None
        and r["ratio_sync_to_answers_p99"] <= 2.0,
        "overruns_le_0.5pct": st["overrun_rate"] <= 0.005,
    }
    return r


def _sets(items: list[str]) -> dict | None:
    """KEY=VALUE (dotted key, YAML value) as a nested config dict."""
    import yaml

    out: dict = {}
    for it in items:
        key, _, value = it.partition("=")
        d = out
        *path, last = key.split(".")
        for p in path:
            d = d.setdefault(p, {})
        d[last] = yaml.safe_load(value)
    return out or None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stack-seconds", type=float, default=60.0)
    ap.add_argument("--floor-seconds", type=float, default=None,
                    help="each bare-Python run (default: as long as the stack's, so that the machine's stalls "
                         "have the same chance to hit either)")
    ap.add_argument("--c-seconds", type=float, default=20.0, help="each C run (a reference)")
    ap.add_argument("--period-us", type=int, default=2000)
    ap.add_argument("--window-us", type=int, default=None, help="collect window (default: the stack's, 0.6 period)")
    ap.add_argument("--neighbour", choices=["none", "bursty", "busy", "idle-spin"], default="none")
    ap.add_argument("--procs", type=int, default=1)
    ap.add_argument("--no-c", action="store_true", help="skip the C floor")
    ap.add_argument("--stack-only", action="store_true", help="only the stack (a quick look; no ratios)")
    ap.add_argument("--drive-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a drive config key for the stack (e.g. drive.presync_us=300), repeatable")
    ap.add_argument("--run-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a daemon config key for the stack (e.g. loop.spin_wait=true), repeatable")
    ap.add_argument("--reps", type=int, default=1, help="with --stack-only: runs of the stack, one after the other")
    ap.add_argument("--axes", default="1", metavar="N[,N...]",
                    help="axes on the one SYNC: N answerers in the floor, N drives in the stack; a list runs each "
                         "(the C floor with one axis only)")
    ap.add_argument("--fifo", default=None, metavar="MASTER,DRIVE",
                    help="SCHED_FIFO priorities (0: normal scheduling) of the floor's master and answerers and "
                         "the stack's daemon and drives (realtime.priority), e.g. 80,70 as the systemd units; "
                         "default: the stack's default realtime.priority of each")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    from hw.config import DriveConfig
    from smofc_daemon.daemon.config import DaemonConfig, LoopConfig

    # the floor under the stack's own default scheduling: its nice and its priorities
    nice = DaemonConfig().realtime.nice
    fifo = (DaemonConfig().realtime.priority, DriveConfig().realtime.priority)
    if a.fifo:
        parts = a.fifo.split(",")
        if len(parts) != 2 or not all(p.strip().isdigit() and 0 <= int(p) <= 99 for p in parts):
            ap.error(f"--fifo {a.fifo!r}: two priorities 0..99 (0: normal scheduling), MASTER,DRIVE")
        fifo = (int(parts[0]), int(parts[1]))
        a.run_set.append(f"realtime.priority={fifo[0]}")
        a.drive_set.append(f"realtime.priority={fifo[1]}")
    axes_list = [int(x) for x in a.axes.split(",")]
    if a.floor_seconds is None:
        a.floor_seconds = a.stack_seconds

    MISSING_LIMIT[0] = LoopConfig().missing_limit
    CMD_TIMEOUT_US[0] = DriveConfig().drive.cmd_timeout_s * 1e6
    PERIOD_US[0] = a.period_us
    window_us = a.window_us or (
        int(LoopConfig().collect_window_s * 1e6) if a.period_us == 2000 else int(0.6 * a.period_us)
    )
    tmp = Path(tempfile.mkdtemp(prefix="smofc-floor-"))
    nb = None
    if a.neighbour != "none":
        total = 2 * (a.floor_seconds + a.c_seconds) + a.stack_seconds + 60
        nb = subprocess.Popen([sys.executable, str(HERE / "noisy_neighbour.py"), "--procs", str(a.procs), "--mode",
                               a.neighbour, "--seconds", str(total)])
        time.sleep(0.5)
    out: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "period_us": a.period_us,
        "window_us": window_us,
        "nice": nice,
        "neighbour": {"mode": a.neighbour, "procs": a.procs if nb else 0},
        "sched_fifo": {"master": fifo[0], "drive": fifo[1]},
        "stack_config": "built-in defaults" if a.period_us == 2000 else f"defaults, core.period_s {a.period_us} us",
    }
    drive_cfg, run_cfg = _sets(a.drive_set), _sets(a.run_set)
    out["overrides"] = {"drive": a.drive_set, "run": a.run_set}
    try:
        if a.stack_only:
            runs = [stack(a.stack_seconds, a.period_us, tmp, f"default-{i}", run_config=run_cfg,
                          drive_config=drive_cfg, axes=axes_list[0]) for i in range(a.reps)]
            out["stack"] = runs[0] if a.reps == 1 else runs
            return _emit(out, a.out)
        exe = None if a.no_c or axes_list != [1] else build_c("floor_exchange.c", tmp)
        by_axes = {}
        for n in axes_list:
            floors = [bare_python(a.floor_seconds, a.period_us, window_us, nice, n, fifo)]
            cs = [] if exe is None else [bare_c(exe, a.c_seconds, a.period_us, window_us, nice)]
            st = stack(a.stack_seconds, a.period_us, tmp, f"default-{n}", run_config=run_cfg, drive_config=drive_cfg,
                       axes=n)
            floors.append(bare_python(a.floor_seconds, a.period_us, window_us, nice, n, fifo))
            if exe is not None:
                cs.append(bare_c(exe, a.c_seconds, a.period_us, window_us, nice))
            by_axes[n] = {"bare_python": floors, "c": cs, "stack": st, "compare": compare(st, floors, cs)}
    finally:
        if nb is not None:
            nb.send_signal(signal.SIGTERM)
            nb.wait(10)
    if len(by_axes) == 1:
        out.update(next(iter(by_axes.values())))
    else:
        out["by_axes"] = by_axes
        out["summary"] = {n: {"floor_p50_us": r["compare"]["floor_bare_python"]["p50_us"],
                              "floor_p99_us": r["compare"]["floor_bare_python"]["p99_us"],
                              "stack_p50_us": r["stack"]["sync_to_answers"]["p50_us"],
                              "stack_p99_us": r["stack"]["sync_to_answers"]["p99_us"],
                              "ratio_p50": r["compare"]["ratio_sync_to_answers_p50"],
                              "ratio_p99": r["compare"]["ratio_sync_to_answers_p99"],
                              "missed_rate": r["stack"]["missed_rate"], "missed_limit": r["compare"]["missed_limit"],
                              "floor_missed_rate": r["compare"]["floor_bare_python"]["missed_rate"],
                              "overruns": r["stack"]["overruns"], "safe_stops": r["stack"]["safe_stops"],
                              "exec_p99_us": r["stack"]["exec"]["p99_us"],
                              "cpu_us_per_tick": r["stack"]["master"]["cpu_us_per_tick"]}
                          for n, r in by_axes.items()}
    return _emit(out, a.out)


def _emit(out: dict, path: str | None) -> int:
    """Print the JSON, and write it to ``path`` too if given."""
    text = json.dumps(out, indent=2)
    print(text)
    if path:
        Path(path).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
