"""What the plant costs the drive per period, warm and in process (JSON).

One period at 500 Hz is 40 sub-steps of 50 us (the drive's default). The best of
``--reps`` runs of ``--periods`` calls of ``Plant.advance(v, 0.002)`` with a varying
voltage (friction, ripple and the current limit all active). With ``--tree DIR`` the
plant of another checkout is timed instead (a before/after comparison: run both trees
alternately, in one shell, and compare the medians).

Usage: python scripts/bench/plant_cost.py [--periods 5000] [--reps 15] [--tree DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--periods", type=int, default=5000)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--tree", default=str(Path(__file__).resolve().parents[2]))
    a = ap.parse_args()
    sys.path.insert(0, a.tree)
    from hw.plant import Plant
    from hw.params import PlantParams

    plant = Plant(PlantParams())
    runs = []
    for _ in range(a.reps):
        t = time.perf_counter()
        for k in range(a.periods):
            plant.advance(3.0 + math.sin(k / 10), 0.002)
        runs.append((time.perf_counter() - t) / a.periods * 1e6)
    sub = round(0.002 / plant.h)
    print(json.dumps({"tree": a.tree, "substeps_per_period": sub, "us_per_period_best": round(min(runs), 1),
                      "us_per_period_median": round(statistics.median(runs), 1),
                      "us_per_substep_best": round(min(runs) / sub, 2)}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
