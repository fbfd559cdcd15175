"""The loop's timing with Rerun streaming off and on, in one run (JSON).

wake-up latency p99 and overruns with streaming on must be within 10 % of off.
This VM's latency drifts by 2x between runs of a few seconds, so the variants are
interleaved (off, save, serve, off, save, serve, ...) and compared by their medians over
the repetitions. Also the cost of one ring push in the loop's process (the only thing the
loop does for telemetry).

Usage: python scripts/bench/rerun_overhead.py [--seconds 15] [--reps 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from loop_timing import stack  # noqa: E402  (the same stack runner as the loop bench)


def push_cost(n: int = 200_000) -> dict:
    from smofc_daemon.telemetry.ring import FIELDS, RingWriter

    tmp = Path(tempfile.mkdtemp(prefix="smofc-ringbench-"))
    w = RingWriter(tmp / "r", capacity=1 << 16)
    vals = tuple(float(i) for i in range(len(FIELDS)))
    ts = []
    for _ in range(n):
        t = time.perf_counter_ns()
        w.push(*vals)
        ts.append(time.perf_counter_ns() - t)
    ts.sort()
    return {"n": n, "p50_us": ts[n // 2] / 1e3, "p99_us": ts[int(0.99 * n)] / 1e3, "max_us": ts[-1] / 1e3}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="smofc-rerunbench-"))
    variants = {"off": "off", "save": f"save={tmp}/bench.rrd", "serve": "serve"}
    runs: dict[str, list] = {v: [] for v in variants}
    for rep in range(a.reps):
        for name, spec in variants.items():
            r = stack(a.seconds, 0, 0.002, 0.0012, tmp, f"{name}-{rep}", run_sections={"telemetry": {"rerun": spec}})
            runs[name].append({"wake_p99_us": r["wake"]["p99_us"], "overruns": r["overruns"],
                               "exec_p99_us": r["exec"]["p99_us"], "ticks": r["ticks"],
                               "telemetry": r["telemetry"]})
    out: dict = {"seconds": a.seconds, "reps": a.reps, "push": push_cost(), "runs": runs, "median": {}}
    for name, rs in runs.items():
        out["median"][name] = {
            k: statistics.median(x[k] for x in rs) for k in ("wake_p99_us", "overruns", "exec_p99_us")
        }
    off = out["median"]["off"]
    out["ratio_vs_off"] = {name: {k: round(m[k] / off[k], 2) if off[k] else None for k in m}
                           for name, m in out["median"].items() if name != "off"}
    out["target"] = "on within 10 % of off (ratio <= 1.10)"
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
