"""A warming winding on every built-in profile, fault-free (lockstep, the default core):
the plant's thermal model on (hw/plant.py ThermalParams, C_th dT/dt = i^2 R - (T -
T_amb)/R_th), a load that makes the motor work (``--load`` N m from the start), against
the same run with the winding held at ambient (and the core's thermal model off). The
copper warms from 25 degC at the rate its own heat gives: at 0.2 N m (~3.6 A, ~13 W) and
the nominal motor's 12 J/K, ~1.1 K/s
(0.43 %/s of R); with ``--set plant.thermal.C_th=6`` twice that. One JSON line per
profile: detections (all false alarms here), the estimate's RMS error (rpm) warm and at
ambient, R's rise over the run (true, and the core's in-use R), its initial rate (%/s,
from the measured current: alpha i^2 R / C_th) and the core's winding temperature.

    python scripts/warming_winding.py                                   # nominal motor
    python scripts/warming_winding.py --set plant.thermal.C_th=6 --set thermal.C_th=6
    python scripts/warming_winding.py --set plant.thermal.C_th=8.4      # the model 30 % off
    python scripts/warming_winding.py --preset paper                    # the contrast
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

from hw.params import MotorParams, ThermalParams
from smofc.experiments.robustness import PROFILES
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario, set_key


def run(args: tuple) -> dict:
    preset, sets = args
    sc = load_scenario("fault-free", preset=preset)
    for k, v in sets.items():
        sc = set_key(sc, k, str(v))
    res = simulate(sc)
    s = dict(res.summary)
    th = sc.drive.plant.thermal
    # the initial heating rate of R from the current the run drew (5 s after the settle)
    t, i = res.signals["t"], res.signals["i"]
    win = [x for tk, x in zip(t, i) if sc.settle_s <= tk < sc.settle_s + 5.0]
    p0 = sum(x * x for x in win) / max(len(win), 1) * sc.drive.plant.motor.R * sc.drive.plant.scale.r_scale
    s["rate0_percent_per_s"] = 100.0 * th.alpha * p0 / th.C_th if th.enabled else 0.0
    s["R_in_use_end"] = res.signals["R"][-1]
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=150.0, help="s (default: %(default)s)")
    ap.add_argument("--load", type=float, default=0.2, help="N m from the start (default: %(default)s)")
    ap.add_argument("--preset", default=None, help="core preset (default: the robust default)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as smofc sim --set")
    ap.add_argument("--profiles", default=",".join(PROFILES), help="comma-separated (default: every built-in)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default: %(default)s)")
    a = ap.parse_args()
    extra = dict(s.split("=", 1) for s in a.set)
    base = {"duration_s": a.duration, "plant.loads": f"[{{kind: step, at_s: 0, magnitude: {a.load}}}]"}
    profiles = a.profiles.split(",")
    jobs = []
    for prof in profiles:
        ps = PROFILES[prof]
        jobs.append((a.preset, {**ps, **base, "plant.thermal.enabled": "true", **extra}))
        # the same motor held at ambient, and a core told so (its thermal model off)
        jobs.append((a.preset, {**ps, **base, **extra, "plant.thermal.enabled": "false", "thermal.enabled": "false"}))
    with ProcessPoolExecutor(a.workers) as ex:
        out = list(ex.map(run, jobs))
    r0 = MotorParams().R
    t_amb = ThermalParams().T_amb
    for n, prof in enumerate(profiles):
        warm, cold = out[2 * n], out[2 * n + 1]
        print(json.dumps({
            "profile": prof, "detections": warm["detections"], "detections_at_ambient": cold["detections"],
            "estimate_rms_rpm": round(warm["estimate_rms_rpm"], 2),
            "estimate_rms_rpm_at_ambient": round(cold["estimate_rms_rpm"], 2),
            "R_rise_true_percent": round(100 * (warm["R_true_final"] / r0 - 1), 1),
            "R_rise_in_use_percent": round(100 * (warm["R_in_use_end"] / r0 - 1), 1),
            "rate0_percent_per_s": round(warm["rate0_percent_per_s"], 3),
            "winding_T_model_end": None if warm["winding_T_final"] is None else round(warm["winding_T_final"], 1),
            "winding_T_true_end": round(t_amb + (warm["R_true_final"] / r0 - 1) / ThermalParams().alpha, 1),
        }), flush=True)


if __name__ == "__main__":
    main()
