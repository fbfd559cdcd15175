"""What the fast part of eq. (1) says about R on a fault-free run (lockstep, the default
core, constant R): R fitted from the whole signal, from the signal high-passed (least
squares, and instrumental variables with the current some steps before), over the run
after ``--skip`` s, and the spread of a 1 s exponentially weighted fit of the latter. The
fast part is what a slow speed-sensor offset does not touch; its spread is what a tracker
built on it pays. Prints JSON.

    python scripts/r_fast_part.py --duration 20
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from hw.params import MotorParams
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario, set_key


def _highpass(x: np.ndarray, tau: float, h: float) -> np.ndarray:
    a, lp, acc = h / (tau + h), np.empty_like(x), x[0]
    for n, v in enumerate(x):
        acc += a * (v - acc)
        lp[n] = acc
    return x - lp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="s (default: %(default)s)")
    ap.add_argument("--skip", type=float, default=4.0, help="s left out at the start (default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as smofc sim --set")
    a = ap.parse_args()
    sc = set_key(load_scenario("fault-free"), "duration_s", str(a.duration))
    for s in a.set:
        k, v = s.split("=", 1)
        sc = set_key(sc, k, v)
    sig = {k: np.asarray(v) for k, v in simulate(sc).signals.items()}
    h, m = sc.period, sc.core.model
    d = min(m.command_delay_s, h) / h
    i, V, w = sig["i"], sig["V"], sig["w_meas"] * np.pi / 30.0
    k = np.arange(3, len(i))
    # eq. (1) over step k-1 -> k, as rls.py writes it (the old voltage holds d of the step)
    y = d * V[k - 2] + (1 - d) * V[k - 1] - m.L * (i[k] - i[k - 1]) / h - m.Kb * w[k]
    i_mid = 0.5 * (i[k] + i[k - 1])
    sel = slice(int(a.skip / h), None)
    out = {"R_true": MotorParams().R, "whole_signal_ls": float(np.sum(y[sel] * i_mid[sel]) / np.sum(i_mid[sel] ** 2))}
    for tau in (0.1, 0.5):
        yh, ih = _highpass(y, tau, h)[sel], _highpass(i_mid, tau, h)[sel]
        row = {"ls": float(np.sum(yh * ih) / np.sum(ih * ih)), "i_hp_rms_a": float(ih.std())}
        for lag in (2, 3, 4):
            row[f"iv_lag{lag}"] = float(np.sum(yh[lag:] * ih[:-lag]) / np.sum(ih[lag:] * ih[:-lag]))
        # a 1 s memory (lambda 0.998) fit of the lag-3 form: its spread over the run
        lam, szi, szz, est = 1.0 - h / 1.0, 0.0, 0.0, []
        for n in range(3, len(ih)):
            szi, szz = lam * szi + ih[n - 3] * ih[n], lam * szz + ih[n - 3] * yh[n]
            if n * h > 3.0:
                est.append(szz / szi)
        row["iv_lag3_1s_p5_p95"] = [float(np.percentile(est, 5)), float(np.percentile(est, 95))]
        out[f"highpass_{tau}s"] = row
    print(json.dumps(out))


if __name__ == "__main__":
    main()
