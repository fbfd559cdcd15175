"""The motors the commissioning tests identify: the drive's plant scaled by factors drawn
within +-30 %, their true constants, and the accuracy the identification must reach."""

from __future__ import annotations

import random

from hw.params import FrictionParams, MotorParams

NOMINAL, FRICTION = MotorParams(), FrictionParams()
#: the issue's accuracy, relative
BOUNDS = {"R": 0.03, "Kt": 0.03, "Kb": 0.03, "J": 0.05, "L": 0.15, "B": 0.15, "Tc": 0.15}


def draw(seed: int) -> dict[str, float]:
    rng = random.Random(seed)
    return {k: rng.uniform(0.7, 1.3) for k in ("r", "l", "k", "j", "b", "c")}


def plant_config(f: dict[str, float]) -> dict:
    """The drawn motor, its winding held at ambient: the fits are judged against fixed
    constants (a winding warming through the run moves them: B came out +1.3 %, outside
    its noise interval; identify does not model the warming)."""
    return {"plant": {"scale": {"r_scale": f["r"], "l_scale": f["l"], "k_scale": f["k"], "j_scale": f["j"],
                                "b_scale": f["b"]},
                      "friction": {"Tc": FRICTION.Tc * f["c"], "Ts": FRICTION.Ts * f["c"]},
                      "thermal": {"enabled": False}}}


def truth(f: dict[str, float]) -> dict[str, float]:
    return {"R": NOMINAL.R * f["r"], "L": NOMINAL.L * f["l"], "Kt": NOMINAL.Kt * f["k"], "Kb": NOMINAL.Kb * f["k"],
            "J": NOMINAL.J * f["j"], "B": NOMINAL.B * f["b"], "Tc": FRICTION.Tc * f["c"]}


def check_accuracy(res: dict, f: dict[str, float]) -> None:
    true = truth(f)
    bad = {}
    for k, tol in BOUNDS.items():
        est, (lo, hi) = res["params"][k], res["intervals"][k]
        err = est / true[k] - 1.0
        if abs(err) > tol or not lo <= true[k] <= hi:
            bad[k] = (
                f"{est:.6g} vs true {true[k]:.6g} ({err * 100:+.2f} %, bound {tol * 100:g} %) in [{lo:.6g}, {hi:.6g}]"
            )
    assert not bad, bad
