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
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SMOFC = [sys.executable, "-m", "smofc.cli"]
sys.path.insert(0, str(ROOT))

from smofc_common.procs import terminate  # noqa: E402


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
    (out / "drive.yaml").write_text(yaml.safe_dump({"can": can, "drive": {"cmd_timeout": 0.1}}))
    (out / "daemon.yaml").write_text(yaml.safe_dump({
        # recover_holdoff 0: the soak measures the loop across this VM's stalls, so each
        # stop recovers; the hold-off latch is tested in exact time (test_controller_node)
        "can": can, "loop": {"missing_limit": 10, "auto_recover": True, "recover_holdoff": 0.0},
        "core": {"fdi": {"policy": a.policy}},
        "telemetry": {"rerun": f"save={out / 'soak.rrd'}"}}))
    dlog, rlog = open(out / "drive.log", "wb"), open(out / "daemon.log", "wb")
    drive = subprocess.Popen(SMOFC + ["drive", "--config", str(out / "drive.yaml"), "--stats-json",
                                      str(out / "drive-stats.json")], env=env, cwd=ROOT, stdout=dlog, stderr=subprocess.STDOUT)
    time.sleep(1.5)
    daemon = subprocess.Popen(SMOFC + ["run", "--config", str(out / "daemon.yaml"), "--timing-json",
                                       str(out / "daemon.json")], env=env, cwd=ROOT, stdout=rlog, stderr=subprocess.STDOUT)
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
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
