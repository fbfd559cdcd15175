"""Which control period does this host hold on vcan0? The stack (drive + daemon) at each
candidate period, with a tap reading every frame as the tests do, for ``--seconds``.

Made to choose the SocketCAN guest's period (tests/test_socketcan.py, GUEST_TIMING):

    scripts/vm/run.sh .venv/bin/python scripts/bench/guest_period.py --out '$SMOFC_VM_OUT/period.json'

Per candidate: the true speed's mean and range, the ticks run against the nominal
count, overruns, missed samples, detections (fault-free: any is a false alarm), and the
daemon's read / exec / wake-up p99, and the CPU share of the drive, the daemon and the
tap (CPU seconds per second). Prints JSON lines, one per candidate.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from smofc_common.config import deep_merge  # noqa: E402
from tests.support.bus_node import BusNode  # noqa: E402

SMOFC = [sys.executable, "-m", "smofc.cli"]
CAN = {"interface": "socketcan", "channel": "vcan0"}


def cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def candidate(period: float, window: float, seconds: float, d: Path, substep_us: float = 200.0,
              drive_extra: dict | None = None) -> dict:
    drive_cfg, ctrl_cfg = d / "drive.yaml", d / "default.yaml"
    drive_cfg.write_text(
        yaml.safe_dump(
            deep_merge(
                {
                    "can": CAN,
                    "drive": {"cmd_timeout_s": 0.2},
                    "realtime": {"priority": 70},
                    "plant": {"substep_us": substep_us},
                },
                drive_extra or {},
            )
        )
    )
    ctrl_cfg.write_text(yaml.safe_dump({"can": CAN, "core": {"period_s": period},
                                        "loop": {"collect_window_s": window, "missing_limit": 10},
                                        "realtime": {"priority": 80}}))
    drive = subprocess.Popen(SMOFC + ["drive", "--config", str(drive_cfg)], stdout=open(d / "drive.log", "w"),
                             stderr=subprocess.STDOUT, cwd=ROOT)
    ctrl = None
    try:
        with BusNode(CAN["channel"], interface=CAN["interface"], raw=True) as node:
            node.wait_for("DRIVE_HEARTBEAT", 300)
            ctrl = subprocess.Popen(SMOFC + ["run", "--config", str(ctrl_cfg), "--stats-json", str(d / "t.json")],
                                    stdout=open(d / "run.log", "w"), stderr=subprocess.STDOUT, cwd=ROOT)
            node.wait_for("CTRL_HEARTBEAT", 300, pred=lambda v: v["state"] == 2)
            node.pump(time.monotonic() + 6.0)  # past the ramp
            node.clear()
            who = {"drive": drive.pid, "daemon": ctrl.pid, "tap": os.getpid()}
            cpu0 = {k: cpu_s(pid) for k, pid in who.items()}
            node.pump(time.monotonic() + seconds)
            cpu = {k: round((cpu_s(pid) - cpu0[k]) / seconds, 3) for k, pid in who.items()}
            truth = [v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]]
            states = sorted({v["state"] for _, v in node.seen["CTRL_HEARTBEAT"]})
    finally:
        for p in (ctrl, drive):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(60)
    t = json.loads((d / "t.json").read_text())
    tm = t["timing"]
    return {
        "period_s": period,
        "collect_window_s": window,
        "substep_us": substep_us,
        "drive": drive_extra or {},
        "truth_mean_rpm": statistics.mean(truth),
        "truth_min_rpm": min(truth),
        "truth_max_rpm": max(truth),
        "samples": len(truth),
        "nominal": round(seconds / period),
        "states": states,
        "overruns": tm["overruns"],
        "missed_cycles": tm["missed_cycles"],
        "missed_samples": t["counters"]["missed_samples"],
        "detections": t["counters"]["detections"],
        "read_p99_us": tm["read"]["p99_us"],
        "exec_p99_us": tm["exec"]["p99_us"],
        "wake_p99_us": tm["wake"]["p99_us"],
        "cpu_share": cpu,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", default="0.01:0.008,0.01:0.006,0.02:0.012",
                    help="PERIOD:WINDOW[:SUBSTEP_US] triples, s, s, us (the plant's sub-step, default 200; "
                         "default %(default)s)")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--drive", default="{}", metavar="JSON", help="merged into every candidate's drive config")
    ap.add_argument("--out", help="also write the JSON lines here ($VARS expanded)")
    a = ap.parse_args()
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, pair in enumerate(a.candidates.split(",")):
            period, window, *sub = (float(x) for x in pair.split(":"))
            d = Path(tmp) / str(i)
            d.mkdir()
            lines.append(json.dumps(candidate(period, window, a.seconds, d, *sub, drive_extra=json.loads(a.drive))))
            print(lines[-1], flush=True)
    if a.out:
        Path(os.path.expandvars(a.out)).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
