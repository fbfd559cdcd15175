"""How late a bare sleeper wakes on this host, as JSON: the floor under every timing
figure of the stack (no bus, no stack; ``--procs N`` sleepers side by side).

A bare Python loop sleeps to absolute deadlines every ``--period`` s for ``--seconds``
and records how late each wake-up was. On this VM the figures move between good and
bad stretches of minutes; run it next to a stack benchmark to tell which one it saw.

Usage: python scripts/bench/host_jitter.py [--period 0.002] [--seconds 5] [--procs 1]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time


def sleeper(period: float, seconds: float) -> list[float]:
    late = []
    nxt = time.monotonic() + period
    for _ in range(int(seconds / period)):
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        late.append(time.monotonic() - nxt)
        nxt += period
    return late


def summary(late: list[float]) -> dict:
    s = sorted(late)
    n = len(s)
    return {"n": n, "p50_us": round(s[n // 2] * 1e6, 1), "p99_us": round(s[int(n * 0.99)] * 1e6, 1),
            "max_us": round(s[-1] * 1e6, 1), "late_over_1ms_pct": round(100 * sum(x > 1e-3 for x in s) / n, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--period", type=float, default=0.002)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--procs", type=int, default=1)
    a = ap.parse_args()
    with mp.Pool(a.procs) as pool:
        runs = pool.starmap(sleeper, [(a.period, a.seconds)] * a.procs)
    print(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M:%S"), "period_s": a.period, "procs": a.procs,
                      "sleepers": [summary(r) for r in runs]}, indent=1))


if __name__ == "__main__":
    main()
