"""``smofc identify`` over SocketCAN at several control periods: what the commissioning
run prints and whether it ends with ``identified.yaml``.

The commissioning experiments are written for the shipped 2 ms: the L steps are 60 ms
(3 L/R of the motor family) and the L fit needs samples well inside L/R = 10 ms. In the
emulated guest (Python ~17x slower) the loop holds 20 ms (``guest_period.py``), so this
measures, rather than assumes, what a full commissioning over vcan0 does there:

    scripts/vm/run.sh .venv/bin/python scripts/bench/identify_guest.py \\
        --out '$SMOFC_VM_OUT/identify.json'

Each period: the drive (shipped drive.yaml, ``can:`` from configs/can-socketcan.yaml,
watchdog 10 periods, SCHED_FIFO 70), then ``smofc identify`` on the shipped default
(``can:`` swapped, ``core.period_s`` set, SCHED_FIFO 80). Prints JSON: exit code, the
lines it wrote, wall time, and the drive's counters.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchout import emit  # noqa: E402  (this directory: sys.path[0] when run as a script)
from smofc_common.config import deep_merge  # noqa: E402
from smofc_common.procs import terminate  # noqa: E402

SMOFC = [sys.executable, "-m", "smofc.cli"]


def one_period(period: float, can: dict, tmp: Path, timeout: float) -> dict:
    d = tmp / f"p{period * 1e3:g}ms"
    d.mkdir()
    # the guest's drive settings (tests/test_socketcan.py GUEST_TIMING) at its periods;
    # the shipped sub-step and latch at the shipped 2 ms
    slow = period >= 0.01
    over = {"drive": {"can": can, "drive": {"cmd_timeout_s": max(0.02, 10 * period),
                                            "presync_us": 5000.0 if slow else 2000.0},
                      "realtime": {"priority": 70},
                      "plant": {"substep_us": 1000.0 if slow else 50.0}},
            "default": {"can": can, "core": {"period_s": period},
                        "loop": {"collect_window_s": 0.6 * period}, "realtime": {"priority": 80}}}
    paths = {}
    for name in ("drive", "default"):
        data = deep_merge(yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text()), over[name])
        paths[name] = d / f"{name}.yaml"
        paths[name].write_text(yaml.safe_dump(data))
    drive_log = open(d / "drive.log", "wb")
    drive = subprocess.Popen(SMOFC + ["drive", "--config", str(paths["drive"]), "--stats-json",
                                      str(d / "drive-stats.json")], stdout=drive_log, stderr=subprocess.STDOUT,
                             cwd=ROOT)
    try:
        deadline = time.monotonic() + 300
        while b"drive up on" not in (d / "drive.log").read_bytes():
            if drive.poll() is not None or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        time.sleep(2.0)
        t0 = time.monotonic()
        try:
            r = subprocess.run(SMOFC + ["identify", "--config", str(paths["default"]), "--out", str(d / "ident")],
                               capture_output=True, text=True, cwd=ROOT, timeout=timeout)
            rc, text = r.returncode, r.stdout + r.stderr
        except subprocess.TimeoutExpired as exc:
            rc, text = None, f"timed out after {timeout:g} s: {exc.stderr!s:.2000}"
        wall = time.monotonic() - t0
    finally:
        terminate(drive, 60.0)
    stats = json.loads((d / "drive-stats.json").read_text()) if (d / "drive-stats.json").exists() else None
    return {"period_s": period, "rc": rc, "wall_s": round(wall, 1), "lines": text.strip().splitlines()[-30:],
            "identified_yaml": (d / "ident" / "identified.yaml").exists(), "drive_stats": stats,
            "drive_log_tail": (d / "drive.log").read_text()[-1500:]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", default="0.002,0.01,0.02", help="comma-separated control periods, s")
    ap.add_argument("--timeout", type=float, default=600.0, help="per identify run, s")
    ap.add_argument("--out", help="also write the JSON here ($VARS expanded)")
    a = ap.parse_args()
    can = yaml.safe_load((ROOT / "configs" / "can-socketcan.yaml").read_text())["can"]
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for p in (float(x) for x in a.periods.split(",")):
            runs.append(one_period(p, can, Path(tmp), a.timeout))
    out = {"where": "guest (emulated)" if os.environ.get("SMOFC_GUEST") == "1" else "native", "can": can,
           "runs": runs}
    return emit(out, a.out)


if __name__ == "__main__":
    raise SystemExit(main())
