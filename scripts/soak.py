"""Soak: the full real-time stack for MINUTES with periodic faults and clears (JSON).

Drive + daemon (+ the telemetry process with --rerun save=) on a private local bus. Every
``--every`` seconds an abrupt sensor fault is injected and cleared 4 s later; each
injection must be followed by a detection within 2 s (from the daemon's log), unless the
feedback was already on the estimate when it came (an earlier detection not re-admitted
yet: the fault never reaches the loop; counted apart). RSS and open
descriptors of each process are sampled each minute. Prints one JSON object.

Usage: python scripts/soak.py --minutes 30 [--every 20] [--out DIR]   (scripts/soak.sh)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SMOFC = [sys.executable, "-m", "smofc.cli"]
sys.path.insert(0, str(ROOT))

from smofc_common.procs import terminate  # noqa: E402

#: the shipped period (s); samples missing in a row before SAFE_STOP in the soak's config
PERIOD, MISSING_LIMIT = 0.002, 10


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def fds(pid: int) -> int | None:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def log_times(path: Path, pattern: str) -> list[float]:
    """Wall times (s since the epoch) of the log lines matching ``pattern``."""
    out = []
    for line in path.read_text(errors="replace").splitlines():
        if re.search(pattern, line):
            try:
                out.append(datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp())
            except ValueError:
                pass
    return out


# the recording's modes and states: the DBC's CTRL_STATUS.mode and CTRL_HEARTBEAT.state
from smofc_daemon.core.fdi import ESTIMATED, SENSOR  # noqa: E402
from smofc_daemon.daemon.supervision import RUNNING, SAFE_STOP  # noqa: E402


def read_recording(path: Path, period: float) -> dict[str, np.ndarray]:
    """The recording's per-sample streams on one tick axis (k = sample_time / period):
    measured, true and estimated speed (rpm), feedback mode and state; NaN where a tick
    has no value (the estimate is NaN on a tick the core did not run: no sample)."""
    from rerun.chunk import RrdReader

    want = {"/speed/measured": "w_meas", "/speed/true": "w_true", "/speed/estimate": "w_hat",
            "/mode/feedback": "mode", "/mode/state": "state"}
    parts: dict[str, list] = {name: [] for name in want.values()}
    for ch in RrdReader(str(path)).stream():
        name = want.get(str(ch.entity_path))
        if ch.is_static or name is None or "sample_time" not in ch.timeline_names:
            continue
        rb = ch.to_record_batch()
        ticks = np.rint(rb.column("sample_time").to_numpy().astype("int64") / (period * 1e9)).astype("int64")
        vals = np.array([v[0] if v else np.nan for v in rb.column("Scalars:scalars").to_pylist()], dtype=float)
        parts[name].append((ticks, vals))
    k_max = max((int(t.max()) for ps in parts.values() for t, _ in ps), default=-1)
    out = {}
    for name, ps in parts.items():
        a = np.full(k_max + 1, np.nan)
        for t, v in ps:
            a[t] = v
        out[name] = a
    return out


def switches(rec: dict[str, np.ndarray], missing_limit: int) -> dict:
    """From the recording, sample-exact: each abrupt fault's onset (the first sample the
    sensor read 0 rpm while the motor turned) and the samples to the switch; every switch
    to the estimate without a fault; every entry into SAFE_STOP with the samples missing
    in a row before it."""
    w, true, mode, state, hat = rec["w_meas"], rec["w_true"], rec["mode"], rec["state"], rec["w_hat"]
    used = np.isfinite(hat)  # the core ran on a sample this tick
    # a fault lasts while the sensor reads 0 (whatever the motor does meanwhile: a stop
    # at 0 V lets it coast below any speed); it starts on a sample reading 0 while the
    # motor turns. Over the ticks with a sample and a true speed (DRIVE_TRUTH matched by
    # counter: a tick without it says nothing of the fault)
    onsets, prev = [], False
    for k in np.flatnonzero(used & np.isfinite(true)):
        reads_zero = bool(w[k] == 0.0)
        if reads_zero and not prev and abs(true[k]) > 50.0:
            onsets.append(int(k))
        prev = reads_zero
    delays, covered, fault_switches = [], 0, set()
    for k0 in onsets:
        before = [k for k in range(k0 - 1, max(k0 - 50, -1), -1) if used[k]]
        if before and mode[before[0]] == ESTIMATED:
            covered += 1  # already on the estimate: the fault never reached the feedback
            continue
        on = np.flatnonzero(mode[k0:] == ESTIMATED)
        delays.append(int(on[0]) if len(on) else None)
        if len(on):
            fault_switches.add(k0 + int(on[0]))
    # switches to the estimate: a tick on ESTIMATED whose last tick with a mode was SENSOR
    entered, last = [], None
    for k in np.flatnonzero(np.isfinite(mode)):
        if mode[k] == ESTIMATED and last == SENSOR:
            entered.append(int(k))
        last = mode[k]
    spontaneous = [k for k in entered if k not in fault_switches]

    def missing_in_row(k: int) -> int:
        """Ticks without a sample in a row, ending at tick ``k``."""
        n = 0
        while k - n >= 0 and not used[k - n]:
            n += 1
        return n

    stops, last = [], None
    for k in np.flatnonzero(np.isfinite(state)):
        if state[k] == SAFE_STOP and last == RUNNING:
            stops.append(int(k))
        last = state[k]
    return {"onsets": len(onsets), "already_on_estimate": covered, "switch_samples": delays,
            "spontaneous_switches": [{"k": k, "missing_in_last_50": int(np.sum(~used[max(k - 50, 0):k]))}
                                     for k in spontaneous],
            "safe_stops": [{"k": k, "missing_in_row": missing_in_row(k)} for k in stops],
            "missing_limit": missing_limit}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, required=True)
    ap.add_argument("--every", type=float, default=20.0, help="s between fault injections")
    ap.add_argument("--out", help="directory for logs and configs (default: a temporary one)")
    ap.add_argument("--policy", choices=["paper", "robust"], default="robust",
                    help="switching policy (default robust, as configs/demo.yaml; paper chatters on re-admission)")
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="smofc-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "SMOFC_BUS_DIR": str(out / "bus")}
    ch = "soak"
    can = {"interface": "localbus", "channel": ch}
    (out / "drive.yaml").write_text(yaml.safe_dump({"can": can, "drive": {"cmd_timeout_s": 0.1}}))
    (out / "daemon.yaml").write_text(yaml.safe_dump({
        # recover_holdoff_s 0: the soak measures the loop across this VM's stalls, so each
        # stop recovers; the hold-off latch is tested in exact time (test_controller_node)
        "can": can, "loop": {"missing_limit": MISSING_LIMIT, "auto_recover": True, "recover_holdoff_s": 0.0},
        "core": {"fdi": {"policy": a.policy}},
        "telemetry": {"rerun": f"save={out / 'soak.rrd'}"}}))
    dlog, rlog = open(out / "drive.log", "wb"), open(out / "daemon.log", "wb")
    drive = subprocess.Popen(
        SMOFC + ["drive", "--config", str(out / "drive.yaml"), "--stats-json", str(out / "drive-stats.json")],
        env=env,
        cwd=ROOT,
        stdout=dlog,
        stderr=subprocess.STDOUT,
    )
    time.sleep(1.5)
    daemon = subprocess.Popen(
        SMOFC + ["run", "--config", str(out / "daemon.yaml"), "--stats-json", str(out / "daemon.json")],
        env=env,
        cwd=ROOT,
        stdout=rlog,
        stderr=subprocess.STDOUT,
    )
    procs = {"daemon": daemon, "drive": drive}
    injections: list[float] = []
    samples: list[dict] = []
    try:
        # start-up (on a loaded machine it can take a while) and the 2 s ramp: the
        # baseline and the first injection come after them
        t_up = time.monotonic() + 60.0
        while time.monotonic() < t_up and not log_times(out / "daemon.log", r"-> RUNNING"):
            time.sleep(0.2)
        time.sleep(3.0)
        t_end = time.monotonic() + a.minutes * 60.0
        next_sample = 0.0
        next_inject = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_sample:
                next_sample = now + 60.0
                samples.append({name: {"rss_kb": rss_kb(p.pid), "fds": fds(p.pid)} for name, p in procs.items()})
            if now >= next_inject and now + 6.0 < t_end:
                next_inject = now + a.every
                injections.append(time.time())
                subprocess.run(SMOFC + ["inject", "abrupt", "--can-channel", ch, "--no-confirm"], env=env, cwd=ROOT,
                               capture_output=True)
                time.sleep(4.0)
                subprocess.run(SMOFC + ["inject", "clear", "--can-channel", ch, "--no-confirm"], env=env, cwd=ROOT,
                               capture_output=True)
            time.sleep(0.5)
        samples.append({name: {"rss_kb": rss_kb(p.pid), "fds": fds(p.pid)} for name, p in procs.items()})
        alive = {name: p.poll() is None for name, p in procs.items()}
    finally:
        for p in (daemon, drive):
            terminate(p, 20)
        dlog.close()
        rlog.close()
    time.sleep(1.0)  # the telemetry process finishes its last batch
    # An injection's time is when the drive took it (its log), not when the CLI was
    # started: a Python tool's start-up on a loaded machine can take seconds, and that
    # is not the stack's detection delay.
    taken = log_times(out / "drive.log", r"fault abrupt .* scheduled at")
    injections = [min((d for d in taken if d >= t - 0.5), default=t) for t in injections]
    dets = log_times(out / "daemon.log", r"smofc\.daemon INFO detection at tick")
    readm = log_times(out / "daemon.log", r"smofc\.daemon INFO readmission at tick")
    hit = [any(0.0 <= d - t <= 2.0 for d in dets) for t in injections]

    def on_estimate(t: float) -> bool:
        """Was the feedback already on the estimate at ``t`` (an earlier detection not yet
        followed by a re-admission)? Then the fault never reached the loop."""
        last_d = max((d for d in dets if d < t), default=None)
        last_r = max((r for r in readm if r < t), default=None)
        return last_d is not None and (last_r is None or last_r < last_d)

    stops = log_times(out / "daemon.log", r"WARNING SAFE_STOP")
    runs = log_times(out / "daemon.log", r"-> RUNNING")

    def stopped(t: float) -> bool:
        """Was the loop in SAFE_STOP at ``t`` (0 V: there is no feedback to protect)?"""
        last_s = max((x for x in stops if x < t), default=None)
        last_r = max((x for x in runs if x < t), default=None)
        return last_s is not None and (last_r is None or last_r < last_s)

    covered = [not h and on_estimate(t) for h, t in zip(hit, injections)]
    halted = [not h and not c and stopped(t) for h, c, t in zip(hit, covered, injections)]
    explained = [d for d in dets if any(0.0 <= d - t <= 2.0 for t in injections)]
    tj = json.loads((out / "daemon.json").read_text())
    res = {
        "minutes": a.minutes, "policy": a.policy, "out": str(out), "alive_at_end": alive,
        "cycles": tj["ticks"], "overruns": tj["timing"]["overruns"], "missed_cycles": tj["timing"]["missed_cycles"],
        "missed_samples": tj["counters"]["missed_samples"],
        "injections": len(injections), "detected": sum(hit), "already_on_estimate": sum(covered),
        "in_safe_stop": sum(halted), "missed_detections": len(hit) - sum(hit) - sum(covered) - sum(halted),
        "detections_without_injection": len(dets) - len(explained),
        "safe_stops": len(stops),
        "telemetry": tj.get("telemetry"),
        "start": samples[0], "end": samples[-1],
        "growth": {name: {k: (samples[-1][name][k] or 0) - (samples[0][name][k] or 0) for k in ("rss_kb", "fds")}
                   for name in procs},
        "samples": samples,
    }
    rrd = out / "soak.rrd"
    if rrd.exists():
        res["recording"] = switches(read_recording(rrd, PERIOD), MISSING_LIMIT)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
