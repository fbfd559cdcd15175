"""Load to run the test suite or a benchmark beside: N processes on this machine's CPUs.

``busy``: each process spins forever (a saturated machine). ``bursty``: each alternates
random 50-400 ms CPU bursts with 50-500 ms idle, like a noisy neighbour on a shared host
(what CI's machine sometimes is). ``idle-spin``: each process spins under SCHED_IDLE, pinned
to CPU i mod the CPUs, so it runs only when nothing else wants that CPU: the CPUs never
halt (on this VM a halted vCPU is woken late and runs cold, so this shows what the idle
wake-ups cost; the kernel's ``idle=poll`` does the same from boot). Stops after --seconds
or on SIGTERM/SIGINT.

Usage: python scripts/bench/noisy_neighbour.py --procs 3 --mode bursty --seconds 900 &
       scripts/test.sh; kill %1
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import random
import signal
import sys
import time


def burn(mode: str, seconds: float, seed: int) -> None:
    rng = random.Random(seed)
    if mode == "idle-spin":
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, [cpus[seed % len(cpus)]])
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = end if mode != "bursty" else min(end, time.monotonic() + rng.uniform(0.05, 0.4))
        while time.monotonic() < t:
            pass
        if mode == "bursty":
            time.sleep(rng.uniform(0.05, 0.5))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--procs", type=int, default=2)
    ap.add_argument("--mode", choices=["busy", "bursty", "idle-spin"], default="bursty")
    ap.add_argument("--seconds", type=float, default=900.0)
    a = ap.parse_args()
    ps = [mp.Process(target=burn, args=(a.mode, a.seconds, i), daemon=True) for i in range(a.procs)]
    for p in ps:
        p.start()

    def stop(*_):
        for p in ps:
            p.terminate()
        sys.exit(0)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    for p in ps:
        p.join()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
