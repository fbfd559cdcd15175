"""How ``smofc sweep``'s engine scales: runs per second serially (this process), on a Dask
LocalCluster of 1 and 2 workers, and on the peer it replaced (concurrent.futures'
process pool, what ``smofc experiment`` used before Dask); the scheduling overhead
per task. JSON on stdout.

The runs are the study's own tasks (smofc/sweep/task.py on RunSpecs of smofc/sweep/study.py):
the incipient scenario, 10 s each, seeds 0..N-1. Each pool is started and warmed (every
worker has imported the simulator) before it is timed; its start-up is reported apart.
A floor beside them: the same simulations in two bare forked processes with nothing
between them (``floor_2``), and a pure-Python loop one and two at a time (``cpu_floor``):
what two cores give at all.
Overhead per task, two ways: (a) a no-op task's round trip through a 1-worker cluster,
(b) a 1-worker cluster's time per run minus the serial time per run. Every variant is
timed once a round, in turn, against the serial block of the same round (this VM's speed
drifts). Targets: >= 1.7x on 2 cores against serial; overhead per task < 5 %
of a 10 s run.

Usage: python scripts/bench/sweep_scaling.py [--runs 12] [--rounds 8] [--noop 200]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor


def noop(x):
    return x


def simulate_all(specs) -> int:
    """The floor's work: the same runs, nothing sent back but a count."""
    from smofc.sweep import task

    for sp in specs:
        task.run(sp)
    return len(specs)


def spin(n: int) -> float:
    """Pure-Python arithmetic: what one core does with no memory traffic to speak of."""
    x = 0
    for i in range(n):
        x += i * i % 7
    return float(x)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=12, help="runs per block")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--noop", type=int, default=200, help="no-op tasks per round")
    a = ap.parse_args()

    from smofc.sweep import task
    from smofc.sweep.engine import Engine
    from smofc.sweep.study import parse

    runs = parse({"base": "incipient", "duration_s": 10, "seeds": a.runs}).runs
    warm = parse({"base": "incipient", "duration_s": 0.5, "seeds": 4}).runs

    import multiprocessing as mp

    # the floor's pool is forked first, before any Dask thread exists in this process
    floor = mp.get_context("fork").Pool(2)
    starts: dict[str, float] = {}

    def started(name, make):
        t0 = time.perf_counter()
        pool = make()
        return pool, starts.setdefault(name, time.perf_counter() - t0)

    serial = Engine(serial=True).__enter__()
    d1, _ = started("dask_1", lambda: Engine(workers=1).__enter__())
    d2, _ = started("dask_2", lambda: Engine(workers=2).__enter__())
    pp, _ = started("process_pool_2", lambda: ProcessPoolExecutor(max_workers=2))
    try:
        for e in (d1, d2):  # every worker has imported the simulator before anything is timed
            list(e.map(task.run, warm, "warm", progress=False))
        list(pp.map(task.run, warm))
        floor.map(simulate_all, [warm[:2], warm[2:]], chunksize=1)
        variants = {
            "serial": lambda: [r for _, r in serial.map(task.run, runs, "b", progress=False)],
            "dask_1": lambda: [r for _, r in d1.map(task.run, runs, "b", progress=False)],
            "dask_2": lambda: [r for _, r in d2.map(task.run, runs, "b", progress=False)],
            "process_pool_2": lambda: list(pp.map(task.run, runs)),
            "floor_2": lambda: [None] * sum(floor.map(simulate_all, [runs[0::2], runs[1::2]], chunksize=1)),
        }
        walls: dict[str, list[float]] = {k: [] for k in variants}
        noop_s: list[float] = []
        cpu: list[float] = []
        # The VM's speed drifts by up to 1.5x over minutes (a single process's run time went
        # 0.11 -> 0.17 s between two blocks): every variant runs once a round, one after the
        # other, and each is compared with the serial block of its own round
        for _ in range(a.rounds):
            for k, fn in variants.items():
                t0 = time.perf_counter()
                assert len(fn()) == len(runs)
                walls[k].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            list(d1.map(noop, range(a.noop), "noop", progress=False))
            noop_s.append((time.perf_counter() - t0) / a.noop)
            t0 = time.perf_counter()
            spin(3_000_000)
            one = time.perf_counter() - t0
            t0 = time.perf_counter()
            floor.map(spin, [3_000_000, 3_000_000], chunksize=1)
            cpu.append(2 * one / (time.perf_counter() - t0))
    finally:
        for e in (d1, d2):
            e.close()
        pp.shutdown()
        floor.close()

    def ratio(k):  # median over rounds of serial / variant: the speed-up
        return statistics.median(s / v for s, v in zip(walls["serial"], walls[k]))

    run_s = statistics.median(walls["serial"]) / a.runs
    per_task_b = statistics.median((v - s) / a.runs for s, v in zip(walls["serial"], walls["dask_1"]))
    per_task_a = statistics.median(noop_s)
    res: dict = {"runs_per_block": a.runs, "rounds": a.rounds, "scenario": "incipient, 10 s", "cpus": os.cpu_count()}
    res["wall_s"] = {k: [round(x, 3) for x in v] for k, v in walls.items()}
    res["runs_per_s"] = {k: round(a.runs / statistics.median(v), 2) for k, v in walls.items()}
    res["speedup_vs_serial"] = {k: round(ratio(k), 3) for k in walls if k != "serial"}
    res["dask_2_vs_process_pool_2"] = round(
        statistics.median(p / d for p, d in zip(walls["process_pool_2"], walls["dask_2"])), 3
    )
    res["cpu_floor_speedup_2"] = round(statistics.median(cpu), 3)
    res["startup_s"] = {k: round(v, 2) for k, v in starts.items()}
    res["run_s_serial"] = round(run_s, 4)
    res["overhead_per_task_s"] = {"noop_round_trip": round(per_task_a, 5), "dask_1_minus_serial": round(per_task_b, 5)}
    res["overhead_percent_of_run"] = {k: round(100 * v / run_s, 2) for k, v in res["overhead_per_task_s"].items()}
    res["targets"] = {"speedup_2_workers": 1.7, "overhead_percent": 5.0,
                      "met": res["speedup_vs_serial"]["dask_2"] >= 1.7
                      and max(res["overhead_percent_of_run"].values()) < 5.0}
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":  # the pools' worker processes import this file: no work at import
    raise SystemExit(main())
