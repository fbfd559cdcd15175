"""Lockstep simulator speed: simulated seconds per wall second, JSON.

Side by side in one run: the default scenario set-up (500 us plant sub-steps), the
real-time drive's 50 us sub-steps, and the loop with the RLS feature on, on the core this
process runs (SMOFC_CORE; scripts/bench/compiled_core.py sets both side by side). Target:
>= 500x real time for the default, compiled.
Usage: python scripts/bench/sim_speed.py [--scenario fault-free] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import statistics

from smofc.sim.scenario import set_key
from smofc_common import compiled
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario

VARIANTS = {
    "default": [],
    "substep_50us": [("plant.substep_us", "50")],
    "rls_on": [("rls.enabled", "true")],
    "pi_controller": [("controller.kind", "pi")],
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="fault-free")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    out = {"scenario": a.scenario, "core": compiled.active(), "target_realtime_factor": 500}
    for name, sets in VARIANTS.items():
        factors = []
        for _ in range(a.repeat):
            sc = load_scenario(a.scenario)
            for k, v in sets:
                sc = set_key(sc, k, v)
            s = simulate(sc).summary
            factors.append(s["sim_seconds"] / s["wall_seconds"])
        out[name] = {
            "realtime_factor_median": round(statistics.median(factors), 1),
            "realtime_factor_min": round(min(factors), 1),
            "us_per_tick": round(2000 / statistics.median(factors), 1),
        }
    base = out["default"]["realtime_factor_median"]
    out["ratios_vs_default"] = {n: round(out[n]["realtime_factor_median"] / base, 2) for n in VARIANTS}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
