"""The daemon's loop timing next to cyclictest, in one run (JSON).

For each scheduling variant (normal; SCHED_FIFO 80) it runs cyclictest (Debian
rt-tests, installed if missing) at the same period and priority, then the real stack
(smofc drive + smofc run on a private local bus) for the same time, and reads the
daemon's own statistics (`smofc run --stats-json`). Also the loop at 1 kHz and 2 kHz
(normal scheduling), the loop with no drive, and the opt-in pinned + polling profile.
cyclictest runs twice: alone, and beside the running stack (the machine's own latency
under the same load). Targets: wake-up p99 <= 2x cyclictest's; exec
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
SMOFC = [sys.executable, "-m", "smofc.cli"]


def cyclictest(period_us: int, prio: int, seconds: float) -> dict:
    if shutil.which("cyclictest") is None:
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "rt-tests"],
            check=False,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
        )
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


def stack(
    seconds: float,
    prio: int,
    period: float,
    window: float,
    tmp: Path,
    tag: str,
    drive_extra: dict | None = None,
    drive_rt: dict | None = None,
    loop_extra: dict | None = None,
    rt_extra: dict | None = None,
    with_drive: bool = True,
    beside=None,
    run_sections: dict | None = None,
) -> dict:
    """Run drive + daemon for ``seconds``; ``beside(seconds)`` runs meanwhile (cyclictest)."""
    env = os.environ.copy()
    env["SMOFC_BUS_DIR"] = str(tmp / f"bus-{tag}")
    ch = "bench"
    (tmp / f"d-{tag}.yaml").write_text(
        yaml.safe_dump(
            {
                "can": {"interface": "localbus", "channel": ch},
                "drive": dict(drive_extra or {}),
                "realtime": {"priority": max(prio - 10, 0), **(drive_rt or {})},
            }
        )
    )
    (tmp / f"r-{tag}.yaml").write_text(
        yaml.safe_dump(
            {
                "can": {"interface": "localbus", "channel": ch},
                "loop": {"missing_limit": 1000, "collect_window_s": window, **(loop_extra or {})},
                "realtime": {"priority": prio, **(rt_extra or {})},
                "core": {"period_s": period},
                **(run_sections or {}),
            }
        )
    )
    tj = tmp / f"timing-{tag}.json"
    d = None
    if with_drive:
        d = subprocess.Popen(SMOFC + ["drive", "--config", str(tmp / f"d-{tag}.yaml")], env=env, cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(1.5)
    r = subprocess.Popen(SMOFC + ["run", "--config", str(tmp / f"r-{tag}.yaml"), "--stats-json", str(tj)], env=env,
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    side = None
    if beside is not None:
        time.sleep(1.0)  # the daemon is in its loop
        side = beside(seconds)
    else:
        time.sleep(seconds)
    r.send_signal(signal.SIGTERM)
    r.wait(30)
    if d is not None:
        d.send_signal(signal.SIGTERM)
        d.wait(30)
    data = json.loads(tj.read_text())
    tm = data["timing"]
    out = {"ticks": data["ticks"], "wake": tm["wake"], "exec": tm["exec"], "read": tm["read"],
           "update": tm["update"], "write": tm["write"], "sync_to_cmd": tm["sync_to_cmd"],
           "overruns": tm["overruns"], "overruns_exec": tm["overruns_exec"], "missed_cycles": tm["missed_cycles"],
           "missed_samples": data["counters"]["missed_samples"], "telemetry": data.get("telemetry")}
    return out if side is None else {"smofc": out, "beside": side}


def _ratio(a, b):
    return round(a / b, 2) if a and b else None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="smofc-loopbench-"))
    sec = a.seconds
    out: dict = {"seconds": sec}
    for name, prio in (("normal", 0), ("fifo80", 80)):
        alone = cyclictest(2000, prio, sec)
        ours = stack(sec, prio, 0.002, 0.0012, tmp, name)
        # cyclictest again, this time while the stack runs: the machine's own wake-up
        # latency under the same load (the stack's figures from this run are not used)
        loaded = stack(sec, prio, 0.002, 0.0012, tmp, name + "-ct",
                       beside=lambda s, p=prio: cyclictest(2000, p, s))["beside"]
        out[name] = {"cyclictest_alone": alone, "cyclictest_beside_stack": loaded, "smofc": ours,
                     "wake_p99_ratio_vs_cyclictest_alone": _ratio(ours["wake"]["p99_us"], alone["p99_us"]),
                     "wake_p99_ratio_vs_cyclictest_beside_stack": _ratio(ours["wake"]["p99_us"], loaded["p99_us"])}
    # the loop with its peer off: no drive, so no answers and no wake-ups of another
    # process (what the loop costs by itself)
    out["normal_no_drive"] = stack(sec, 0, 0.002, 0.0012, tmp, "nodrive", with_drive=False)
    # the hybrid wait: woken 300 us early and polling to the deadline (the drive polls
    # from 300 us before the SYNC it expects): the tick starts on an awake core
    out["normal_wake_early"] = stack(sec, 0, 0.002, 0.0012, tmp, "early", drive_extra={"spin_us": 300},
                                     loop_extra={"wake_early_s": 0.0003})
    out["normal_wake_early"]["wake_p99_ratio_vs_cyclictest_alone"] = _ratio(
        out["normal_wake_early"]["wake"]["p99_us"], out["normal"]["cyclictest_alone"]["p99_us"])
    # opt-in low-latency profile: both processes pinned apart and polling while a frame
    # is due (no wake-up on either side of the round trip)
    out["pinned_polling"] = stack(
        sec,
        0,
        0.002,
        0.0012,
        tmp,
        "pinned",
        drive_extra={"spin_us": 300},
        drive_rt={"cpus": [0]},
        loop_extra={"spin_wait": True, "wake_early_s": 0.0003},
        rt_extra={"cpus": [1]},
    )
    for hz, period, window in (("1kHz", 0.001, 0.0006), ("2kHz", 0.0005, 0.0003)):
        out[hz] = stack(sec, 0, period, window, tmp, hz)
    out["targets"] = {"wake_p99_ratio_max": 2.0, "exec_p99_us_max": 100, "sync_to_cmd_p99_us_max": 500,
                      "overruns_exec_at_2kHz": 0}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
