"""Does a plain Python consumer of ``Client.signals()`` get every sample? (JSON)

Starts N ``smofc drive --node i`` and one ``smofc run`` with ``axes:`` nodes 1..N on a
private local bus (their built-in defaults otherwise: 500 Hz, status every tick), then
iterates ``Client().signals()`` in this process for ``--seconds``, doing nothing with a
sample but count it. Per axis: samples received, the counter gaps the stream saw, the
periods the loop itself skipped (its ``--stats-json`` missed cycles: those ticks sent no
status, so they are gaps but no loss), and what was lost on the way (gaps minus skips)
or dropped for the consumer (overflow). Also this process's CPU per sample (the reader
thread's decoding included).

Usage: python scripts/bench/client_signals.py [--seconds 60] [--axes 1,4] [--out FILE.json]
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
sys.path.insert(0, str(ROOT))
SMOFC = [sys.executable, "-m", "smofc.cli"]

from smofc_common.procs import terminate  # noqa: E402


def run(axes: int, seconds: float, tmp: Path) -> dict:
    import yaml

    from smofc.client import Client

    bus = tmp / f"bus-{axes}"
    env = {**os.environ, "SMOFC_BUS_DIR": str(bus)}
    cfg = tmp / f"run-{axes}.yaml"
    cfg.write_text(yaml.safe_dump({"axes": [{"node": n} for n in range(1, axes + 1)]} if axes > 1 else {}))
    stats = tmp / f"run-{axes}.json"
    log = open(tmp / f"log-{axes}.txt", "wb")
    drives = [subprocess.Popen(SMOFC + ["drive", "--node", str(n)], env=env, stdout=log, stderr=subprocess.STDOUT)
              for n in range(1, axes + 1)]
    daemon = None
    os.environ["SMOFC_BUS_DIR"] = str(bus)
    try:
        time.sleep(1.5)
        daemon = subprocess.Popen(SMOFC + ["run", "--config", str(cfg), "--stats-json", str(stats)], env=env,
                                  stdout=log, stderr=subprocess.STDOUT)
        with Client() as c:
            c.wait_for(lambda a: len(a) == axes and all(s.state == "RUNNING" for s in a.values()), timeout=60.0)
            per: dict[int, int] = {n: 0 for n in range(1, axes + 1)}
            stream = c.signals()
            r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
            end = t0 + seconds
            for s in stream:
                per[s.node] += 1
                if s.t and time.monotonic() >= end:
                    break
            r1, t1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
            stream.close()
            losses = stream.losses()
            frames = c.frames
    finally:
        for p in (daemon, *drives):
            if p is not None:
                terminate(p, 30)
    st = json.loads(stats.read_text())
    skipped = st["timing"]["missed_cycles"]  # the whole run's: an upper bound for the window's
    received = sum(per.values())
    cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    expected = round((t1 - t0) * 500) * axes
    return {"axes": axes, "seconds": round(t1 - t0, 2), "received": received, "per_axis": per,
            "expected_500hz": expected, "received_fraction": round(received / expected, 5),
            "gaps": losses.gaps, "loop_skipped_periods_whole_run": skipped * axes,
            "lost_on_the_way_max": max(0, losses.gaps - skipped * axes), "overflow": losses.overflow,
            "restarts": losses.restarts, "consumer_cpu_us_per_sample": round(1e6 * cpu / max(received, 1), 1),
            "consumer_cpu_fraction": round(cpu / (t1 - t0), 4), "frames_decoded": frames}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--axes", default="1,4")
    ap.add_argument("--out")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="smofc-client-bench-"))
    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "seconds": a.seconds,
           "runs": [run(int(n), a.seconds, tmp) for n in a.axes.split(",")]}
    text = json.dumps(out, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
