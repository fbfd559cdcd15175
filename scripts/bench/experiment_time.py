"""How long `smofc experiment paper` takes, and how well it uses the cores (JSON).

Runs it once with all cores and once with one (`--workers 1`, the same work serially)
and reports wall and CPU seconds and the speed-up.

Usage: python scripts/bench/experiment_time.py [--out DIR] [--skip-serial]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def timed(args: list[str]) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "smofc.cli", *args], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--skip-serial", action="store_true")
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="smofc-exp-"))
    res = {"cores": os.cpu_count(), "all_cores": timed(["experiment", "paper", "--out", str(out / "all")])}
    if not a.skip_serial:
        res["one_core"] = timed(["experiment", "paper", "--out", str(out / "one"), "--workers", "1"])
        res["speedup"] = round(res["one_core"]["wall_s"] / res["all_cores"]["wall_s"], 2)
    res["target_wall_s"] = 120
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
