"""Load to run the test suite or a benchmark beside: N processes on this machine's CPUs.

``busy``: each process spins forever (a saturated machine). ``bursty``: each alternates
random 50-400 ms CPU bursts with 50-500 ms idle, like a noisy neighbour on a shared host
(what CI's machine sometimes is). Stops after --seconds or on SIGTERM/SIGINT.

Usage: python scripts/bench/noisy_neighbour.py --procs 3 --mode bursty --seconds 900 &
       scripts/test.sh; kill %1
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import random
import signal
import sys
import time


def burn(mode: str, seconds: float, seed: int) -> None:
    rng = random.Random(seed)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = end if mode == "busy" else min(end, time.monotonic() + rng.uniform(0.05, 0.4))
        while time.monotonic() < t:
            pass
        if mode == "bursty":
            time.sleep(rng.uniform(0.05, 0.5))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--procs", type=int, default=2)
    ap.add_argument("--mode", choices=["busy", "bursty"], default="bursty")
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
