"""A warming winding on every built-in profile, fault-free (lockstep, the default core):
R rising linearly by ``--rise`` (0.4: 20 -> 120 degC of copper) over ``--duration`` s,
against the same run at constant R. Prints one JSON line per profile: detections (all
false alarms here), the estimate's RMS error (rpm) with and without the rise, the in-use
R at the end against the true one (ohm).

    python scripts/warming_winding.py --duration 40            # 1 %/s
    python scripts/warming_winding.py --duration 80 --set core.rls.max_rate_per_s=0.015
"""

from __future__ import annotations

import argparse
import json

from hw.plant import MotorParams
from smofc.experiments.robustness import PROFILES
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario, set_key


def run(sets: dict[str, object]) -> dict:
    sc = load_scenario("fault-free")
    for k, v in sets.items():
        sc = set_key(sc, k, str(v))
    return simulate(sc).summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=40.0, help="s (default: %(default)s)")
    ap.add_argument("--rise", type=float, default=0.4, help="R's rise over the run, fraction (default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as smofc sim --set")
    a = ap.parse_args()
    extra = dict(s.split("=", 1) for s in a.set)
    for prof, ps in PROFILES.items():
        warm = run({**ps, "duration": a.duration, "r_drift": a.rise, **extra})
        cold = run({**ps, "duration": a.duration, **extra})
        print(json.dumps({"profile": prof, "rate_percent_per_s": round(100 * a.rise / a.duration, 3),
                          "detections": warm["detections"], "estimate_rms_rpm": round(warm["estimate_rms_rpm"], 2),
                          "estimate_rms_rpm_constant_R": round(cold["estimate_rms_rpm"], 2),
                          "R_in_use_end": round(warm.get("rls_R_final", float("nan")), 4),
                          "R_true_end": round(MotorParams().R * (1 + a.rise), 4)}), flush=True)


if __name__ == "__main__":
    main()
