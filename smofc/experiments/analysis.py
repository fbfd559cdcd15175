"""Summaries -> the side-by-side table, the delay curve, its fit, false-alarm rates."""

from __future__ import annotations

import statistics

import numpy as np

from smofc.sweep.stats import poisson_upper


def fit_quadratic(slopes, delays) -> dict:
    """Least squares Dd = a Sf^2 + b Sf + c (the paper's Fig. 13 form)."""
    a, b, c = np.polyfit(np.asarray(slopes, float), np.asarray(delays, float), 2)
    return {"a": float(a), "b": float(b), "c": float(c)}


def eval_fit(fit: dict, sf: float) -> float:
    return fit["a"] * sf * sf + fit["b"] * sf + fit["c"]


def ratio(ours, paper):
    """ours / paper, None when either is missing or the paper's is 0."""
    if ours is None or paper is None or paper == 0:
        return None
    return ours / paper


def row(experiment: str, quantity: str, paper, ours, note: str = "") -> dict:
    r = ratio(ours, paper) if isinstance(paper, (int, float)) and isinstance(ours, (int, float)) else None
    return {"experiment": experiment, "quantity": quantity, "paper": paper, "ours": ours,
            "ratio": None if r is None else round(r, 3), "note": note}


def delay_rows(outcomes: dict, detectors, slopes, seeds) -> list[dict]:
    """Mean and spread of the detection delay per slope and detector. A run without a
    detection counts as its full post-fault time and is reported in ``missed``."""
    rows = []
    for det in detectors:
        for sf in slopes:
            d, missed = [], 0
            for s in seeds:
                o = outcomes[f"sweep/{det}/{sf}/{s}"]
                if o.summary["detection_delay_s"] is None:
                    missed += 1
                    d.append(o.summary["sim_seconds"] - o.summary["fault_at_s"])
                else:
                    d.append(o.summary["detection_delay_s"])
            rows.append({"slope": sf, "detector": det, "mean_s": statistics.fmean(d),
                         "std_s": statistics.stdev(d) if len(d) > 1 else 0.0, "n": len(d), "missed": missed})
    return rows


def far_per_hour(outcomes: dict, detectors) -> dict:
    """Detections per simulated hour of fault-free running, per detector."""
    out = {}
    for det in detectors:
        runs = [o for k, o in outcomes.items() if k.startswith(f"far/{det}/")]
        hours = sum(o.summary["sim_seconds"] for o in runs) / 3600.0
        alarms = sum(o.summary["detections"] for o in runs)
        out[det] = {"alarms": alarms, "hours": hours, "per_hour": alarms / hours if hours else None,
                    # one-sided 95 % upper bound of a Poisson rate (exact for 0 alarms: 3.0/h)
                    "upper95_per_hour": poisson_upper(alarms, hours) if hours else None}
    return out


def bursts(sig, thr_rpm: float = 10.0) -> int:
    """Fault bursts in a run: rising edges of |w_meas - w_true| > thr_rpm."""
    dev = np.abs(np.asarray(sig["w_meas"]) - np.asarray(sig["w_true"])) > thr_rpm
    return int(np.count_nonzero(dev[1:] & ~dev[:-1]) + (1 if dev[0] else 0))


def tracking_after(sig, t_from: float) -> dict:
    """Largest true-speed error after ``t_from``, absolute (rpm) and relative to the
    reference at that instant (%, where |w_ref| > 10 rpm)."""
    t = np.asarray(sig["t"])
    m = t >= t_from
    e = np.asarray(sig["w_true"])[m] - np.asarray(sig["w_ref"])[m]
    ref = np.abs(np.asarray(sig["w_ref"])[m])
    rel = np.abs(e[ref > 10.0]) / ref[ref > 10.0] * 100.0
    return {"max_abs_rpm": float(np.max(np.abs(e))) if len(e) else None,
            "max_rel_pct": float(np.max(rel)) if len(rel) else None,
            "rms_rpm": float(np.sqrt(np.mean(e * e))) if len(e) else None}


def current_tracking(sig, t_from: float) -> float:
    """RMS of i_ref - i after ``t_from`` (A): the current loop's tracking (Fig. 8c)."""
    t = np.asarray(sig["t"])
    m = t >= t_from
    d = np.asarray(sig["i_ref"])[m] - np.asarray(sig["i"])[m]
    return float(np.sqrt(np.mean(d * d)))


def estimate_error(sig, t_from: float = 0.0) -> dict:
    t = np.asarray(sig["t"])
    m = t >= t_from
    e = np.asarray(sig["w_hat"])[m] - np.asarray(sig["w_true"])[m]
    return {"rms_rpm": float(np.sqrt(np.mean(e * e))), "max_abs_rpm": float(np.max(np.abs(e)))}
