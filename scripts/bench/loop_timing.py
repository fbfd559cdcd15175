"""The daemon's loop timing next to cyclictest, in one run (JSON).

For each scheduling variant (normal; SCHED_FIFO 80) it runs cyclictest (Debian
rt-tests, installed if missing) at the same period and priority, then the real stack
(smofc drive + smofc run on a private local bus) for the same time, and reads the
daemon's own statistics (`smofc run --timing-json`). Also the loop at 1 kHz and 2 kHz
(normal scheduling). Targets from issue 4: wake-up p99 <= 2x cyclictest's; exec
p99 <= 100 us; SYNC -> VOLTAGE_CMD p99 <= 500 us; no overrun of our own at 2 kHz.

Usage: python scripts/bench/loop_timing.py [--seconds 15]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
SMOFC = [sys.executable, "-m", "smofc_daemon.cli"]


def cyclictest(period_us: int, prio: int, seconds: float) -> dict:
    if shutil.which("cyclictest") is None:
        subprocess.run(["apt-get", "install", "-y", "-qq", "rt-tests"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    loops = int(seconds * 1e6 / period_us)
    args = ["cyclictest", "-m", "-i", str(period_us), "-l", str(loops), "-q", "-h", "20000", "-t", "1"]
    args += ["-p", str(prio)] if prio else []
    out = subprocess.run(args, capture_output=True, text=True).stdout
    hist = {}
    for line in out.splitlines():
        m = re.match(r"^(\d{6})\s+(\d+)", line)
        if m:
            hist[int(m.group(1))] = int(m.group(2))
    n = sum(hist.values())
    mx = re.search(r"# Max Latencies:\s+(\d+)", out)

    def pct(q):
        acc = 0
        for us in sorted(hist):
            acc += hist[us]
            if acc >= q * n:
                return us
        return None

    return {"n": n, "p50_us": pct(0.5), "p99_us": pct(0.99), "p999_us": pct(0.999),
            "max_us": int(mx.group(1)) if mx else None}


def stack(seconds: float, prio: int, period: float, window: float, tmp: Path) -> dict:
    env = os.environ.copy()
    env["SMOFC_BUS_DIR"] = str(tmp / f"bus-{prio}-{period}")
    ch = "bench"
    (tmp / "d.yaml").write_text(yaml.safe_dump({"can": {"interface": "localbus", "channel": ch},
                                                "drive": {"realtime_priority": max(prio - 10, 0)}}))
    (tmp / "r.yaml").write_text(yaml.safe_dump({"can": {"interface": "localbus", "channel": ch},
                                                "loop": {"missing_limit": 1000, "collect_window": window},
                                                "realtime": {"priority": prio},
                                                "core": {"period": period}}))
    tj = tmp / f"timing-{prio}-{period}.json"
    d = subprocess.Popen(SMOFC + ["drive", "--config", str(tmp / "d.yaml")], env=env, cwd=ROOT,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    r = subprocess.Popen(SMOFC + ["run", "--config", str(tmp / "r.yaml"), "--timing-json", str(tj)], env=env, cwd=ROOT,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(seconds)
    r.send_signal(signal.SIGTERM)
    r.wait(30)
    d.send_signal(signal.SIGTERM)
    d.wait(30)
    data = json.loads(tj.read_text())
    tm = data["timing"]
    return {"ticks": data["ticks"], "wake": tm["wake"], "exec": tm["exec"], "read": tm["read"],
            "sync_to_cmd": tm["sync_to_cmd"], "overruns": tm["overruns"], "missed_cycles": tm["missed_cycles"],
            "missed_samples": data["counters"]["missed_samples"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="smofc-loopbench-"))
    out: dict = {"seconds": a.seconds}
    for name, prio in (("normal", 0), ("fifo80", 80)):
        ct = cyclictest(2000, prio, a.seconds)
        ours = stack(a.seconds, prio, 0.002, 0.0012, tmp)
        out[name] = {"cyclictest": ct, "smofc": ours,
                     "wake_p99_ratio_vs_cyclictest": round(ours["wake"]["p99_us"] / ct["p99_us"], 2) if ct["p99_us"] else None}
    for hz, period, window in (("1kHz", 0.001, 0.0006), ("2kHz", 0.0005, 0.0003)):
        out[hz] = stack(a.seconds, 0, period, window, tmp)
    out["targets"] = {"wake_p99_ratio_max": 2.0, "exec_p99_us_max": 100, "sync_to_cmd_p99_us_max": 500}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
