"""Score variants of the core config the way the robustness grid judges the default (the probe the
"measured on the way" figures of docs/guide/core.md came from).

Per variant (a list of KEY=VALUE --set keys on top of the default): false detections over
the fault-free grid of smofc/experiments/robustness.py (20 s a cell), the incipient
fault's delay for seeds 1-3 (and the paper preset's on the same runs), and the
intermittent scenario's detections against its bursts. JSON on stdout.

Usage: python scripts/tune_robust.py "fdi.cusum_drift_rpm=3" "fdi.cusum_drift_rpm=2.5 fdi.s_deadband_ma=12" ...
(no argument: the default alone).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smofc.experiments.robustness import PLANT_ERRORS, PROFILES  # noqa: E402
from smofc.sim.lockstep import simulate  # noqa: E402
from smofc.sim.scenario import load_scenario, set_key  # noqa: E402


def _run(scenario: str, sets: dict, preset: str | None = None) -> dict:
    sc = load_scenario(scenario, preset=preset)
    for k, v in sets.items():
        sc = set_key(sc, k, str(v))
    return simulate(sc).summary


def score(variant: dict) -> dict:
    grid = {}
    for p, ps in PLANT_ERRORS.items():
        for r, rs in PROFILES.items():
            n = _run("fault-free", {**ps, **rs, "duration_s": 20, **variant})["detections"]
            if n:
                grid[f"{p}/{r}"] = n
    inc = [_run("incipient", {**variant, "seed": s})["detection_delay_s"] for s in (1, 2, 3)]
    paper = [_run("incipient", {"seed": s}, "paper")["detection_delay_s"] for s in (1, 2, 3)]
    inter = _run("intermittent", {**variant, "duration_s": 12})["detections"]
    return {"variant": variant, "grid_false_detections": sum(grid.values()), "where": grid,
            "incipient_delay_s": inc, "paper_preset_incipient_delay_s": paper, "intermittent_detections": inter}


def main() -> int:
    variants = [dict(kv.split("=", 1) for kv in arg.split()) for arg in sys.argv[1:]] or [{}]
    print(json.dumps([score(v) for v in variants], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
