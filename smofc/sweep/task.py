"""What a worker does with one run: the lockstep simulator, and the row it sends back.

A row is the run's summary (smofc/sim/lockstep.py SUMMARY_KEYS), its events as JSON (the
rest of ``smofc sim``'s summary.json), the run time, the hash of the code that ran it and
which process ran it:
a few hundred bytes, not the signals.
"""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import asdict

from smofc.sweep.study import CODE, RunSpec


def run(spec: RunSpec) -> dict:
    """Simulate ``spec`` and return its row (picklable, plain data)."""
    from smofc.sim.lockstep import simulate

    t0 = time.perf_counter()
    res = simulate(spec.scenario, signals=False)  # a row is its summary and events
    return {
        "digest": spec.digest,
        "summary": res.summary,
        "events": json.dumps([asdict(e) for e in res.events]),
        "run_seconds": time.perf_counter() - t0,
        "code": CODE,
        "worker": f"{socket.gethostname()}:{os.getpid()}",  # kept in runs.jsonl, not in the table
    }
