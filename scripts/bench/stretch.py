"""How far this machine stretches a busy tick, as JSON: the floor under the stack's
missing samples.

``floor.py``'s bare exchange does ~30 us of work a tick and is almost never late; the
stack's drive and loop do 100-350 us a tick, and on this VM such a tick now and then takes
4-20 ms of wall time, the process running (state R, on its CPU) all along: the SYNCs
queue unanswered, and the controller counts missing samples. This measures that with no
bus and no stack: ``--procs`` processes side by side (the drive and the loop), each
sleeping to absolute ``--period-us`` deadlines at ``--nice`` and then doing ``--work-us``
of float work, in bare Python and in C (``stretch_work.c``, compiled here), one after
the other in one run. Reported for each: execution p50/p99/max and the ticks whose
execution passed 4 ms, 6 ms (3 periods: the old ``loop.missing_limit``) and 18 ms (9
periods: the default rides through that), per process and summed.

Usage: python scripts/bench/stretch.py [--seconds 60] [--work-us 30,150,350] [--procs 2]
           [--period-us 2000] [--nice -10] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from benchout import build_c, emit  # noqa: E402


def python_worker(seconds: float, work_us: float, period_us: float, nice: int) -> dict:
    """The C worker's loop in bare Python (the same arithmetic, calibrated the same way)."""
    import gc

    gc.disable()
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError:
        pass
    exp, tanh, mono = math.exp, math.tanh, time.monotonic

    def work(n: int) -> float:
        x = 0.1
        for _ in range(n):
            x = 0.9 * x + 0.1 * exp(-x * x) * tanh(x)
        return x

    t = mono()
    work(20000)
    iters = max(1, int(work_us * 20000 / ((mono() - t) * 1e6)))
    period = period_us * 1e-6
    n = int(seconds / period)
    ex = []
    nxt = mono() + period
    for _ in range(n):
        d = nxt - mono()
        if d > 0:
            time.sleep(d)
        t0 = mono()
        work(iters)
        ex.append(mono() - t0)
        nxt += period
        if mono() > nxt:
            nxt = mono() + period  # no burst after a stall
    ex.sort()
    return {"ticks": n, "exec_p50_us": round(ex[n // 2] * 1e6, 1), "exec_p99_us": round(ex[int(n * 0.99)] * 1e6, 1),
            "exec_max_ms": round(ex[-1] * 1e3, 2), "exec_gt_4ms": sum(e > 4e-3 for e in ex),
            "exec_gt_6ms": sum(e > 6e-3 for e in ex), "exec_gt_18ms": sum(e > 18e-3 for e in ex)}


def side_by_side(kind: str, exe: Path | None, a) -> list[dict]:
    """``a.procs`` workers of ``kind`` at once (each its own process); their summaries."""
    args = [str(a.seconds), str(a.work_us_now), str(a.period_us), str(a.nice)]
    if kind == "c":
        cmd = [str(exe), *args]
    else:
        cmd = [sys.executable, __file__, "--worker", *args]
    ps = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(a.procs)]
    return [json.loads(p.communicate()[0]) for p in ps]


def _total(runs: list[dict]) -> dict:
    keys = ("exec_gt_4ms", "exec_gt_6ms", "exec_gt_18ms")
    return {**{k: sum(r[k] for r in runs) for k in keys}, "exec_max_ms": max(r["exec_max_ms"] for r in runs),
            "exec_p50_us": [r["exec_p50_us"] for r in runs]}


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        s, w, p, n = sys.argv[2:6]
        print(json.dumps(python_worker(float(s), float(w), float(p), int(n))))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="per measurement (default: %(default)s)")
    ap.add_argument("--work-us", default="30,150,350", help="work a tick, us, comma-separated (default: %(default)s)")
    ap.add_argument("--procs", type=int, default=2, help="workers side by side (default: %(default)s)")
    ap.add_argument("--period-us", type=float, default=2000.0, help="(default: %(default)s)")
    ap.add_argument("--nice", type=int, default=-10, help="the stack's realtime.nice (default: %(default)s)")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_c("stretch_work.c", Path(tmp), ("-lm",))
        rows = []
        for w in [float(x) for x in a.work_us.split(",")]:
            a.work_us_now = w
            for kind in ("python", "c"):
                runs = side_by_side(kind, exe, a)
                rows.append({"kind": kind, "work_us": w, "procs": a.procs, "total": _total(runs), "per_proc": runs})
    return emit({"date": time.strftime("%Y-%m-%d %H:%M"), "seconds": a.seconds, "period_us": a.period_us,
                 "nice": a.nice, "runs": rows}, a.out)


if __name__ == "__main__":
    sys.exit(main())
