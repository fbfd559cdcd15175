"""A lockstep run's summary from its signals: detection, estimate and tracking figures.

Apart from lockstep.py so that it is compiled with the core (scripts/build_core.py): its
passes over every sample were a sixth of a compiled run's time in the studies (thousands
of short runs). Plain loops in the order the figures always had (a sum of floats adds
left to right from 0.0, as the built-in ``sum`` of Python 3.11 does), so the summaries are
the same doubles compiled and interpreted, and as the committed reports have them.
"""

from __future__ import annotations

import math
from typing import Any

from smofc_daemon.core.fdi import FdiEvent

#: every key of a run's summary (summary.json without its events, a row of ``smofc sweep``'s
#: table), in order; a key that does not apply to a run (no fault, no detection, no online
#: identification) is None, so every run has the same columns
SUMMARY_KEYS = (
    "scenario", "fault_kind", "fault_at_s", "detected_at_s", "detection_delay_s", "detections", "readmissions",
    "false_alarms", "estimate_rms_rpm", "tracking_rms_rpm", "max_speed_error_rpm", "sim_seconds", "wall_seconds",
    "realtime_factor", "finite", "post_fault_peak_deviation_rpm", "post_fault_min_true_over_ref",
    "tracking_rms_after_detection_rpm", "recovery_time_s", "rls_R_final", "rls_Kb_final", "R_true_final",
    "winding_T_final",
)


def sample_times(n: int, h: float) -> list[float]:
    """The times of ``n`` samples of ``h`` s from 0: k h, s."""
    return [k * h for k in range(n)]


def as_floats(xs: list[Any]) -> list[float]:
    """``xs`` as floats (the record's integer column, the feedback mode)."""
    return [float(x) for x in xs]


def rms(xs: list[float]) -> float | None:
    """Root mean square (None for no values)."""
    if not xs:
        return None
    acc = 0.0
    for x in xs:
        acc += x * x
    return math.sqrt(acc / len(xs))


def max_abs(xs: list[float]) -> float | None:
    """The largest |x|, the first of equals (None for no values)."""
    m: float | None = None
    for x in xs:
        a = abs(x)
        if m is None or a > m:
            m = a
    return m


def _first_at(t: list[float], t0: float) -> int:
    """Index of the first sample at or after ``t0`` s (len(t) if none): t is increasing."""
    for k in range(len(t)):
        if t[k] >= t0:
            return k
    return len(t)


def summarise(name: str, fault_kind: str, fault_at: float | None, settle_s: float, period: float,
              sig: dict[str, list[float]], events: list[FdiEvent], wall: float, finite: bool) -> dict[str, Any]:
    """The summary of a run of ``period`` s samples: ``sig`` its signals (t in s, speeds in
    rpm), ``fault_at`` its fault's time (s, None without one), ``settle_s`` where the
    estimate and tracking figures start (s), ``wall`` the seconds it took."""
    t, w_hat, w_true, w_ref = sig["t"], sig["w_hat"], sig["w_true"], sig["w_ref"]
    detections = [e for e in events if e.kind == "detection"]
    after = [e for e in detections if fault_at is not None and e.t >= fault_at]
    before = [e for e in detections if fault_at is None or e.t < fault_at]
    healthy_end = fault_at if fault_at is not None else math.inf
    n = len(t)
    est: list[float] = []
    trk: list[float] = []
    for k in range(_first_at(t, settle_s), n):
        if t[k] < healthy_end:
            est.append(w_hat[k] - w_true[k])
        trk.append(w_true[k] - w_ref[k])
    out: dict[str, Any] = dict.fromkeys(SUMMARY_KEYS)
    out.update({
        "scenario": name,
        "fault_kind": fault_kind,
        "fault_at_s": fault_at,
        "detected_at_s": after[0].t if after else None,
        "detection_delay_s": (after[0].t - fault_at) if after and fault_at is not None else None,
        "detections": len(detections),
        "readmissions": sum(1 for e in events if e.kind == "readmission"),
        "false_alarms": len(before),
        "estimate_rms_rpm": rms(est),
        "tracking_rms_rpm": rms(trk),
        "max_speed_error_rpm": max_abs(trk),
        "sim_seconds": n * period,
        "wall_seconds": wall,
        "realtime_factor": (n * period / wall) if wall > 0 else None,
        "finite": finite,
    })
    if fault_at is not None:
        k0 = _first_at(t, fault_at)
        ref = max(abs(w_ref[k0]), 1e-9) if k0 < n else 1.0
        out["post_fault_peak_deviation_rpm"] = max_abs([w_true[k] - w_ref[k] for k in range(k0, n)])
        low: float | None = None
        if ref > 1e-6:
            for k in range(k0, n):
                x = w_true[k] / ref
                if low is None or x < low:
                    low = x
        out["post_fault_min_true_over_ref"] = low
        if after:
            tail = range(_first_at(t, after[0].t), n)
            err = [w_true[k] - w_ref[k] for k in tail]
            out["tracking_rms_after_detection_rpm"] = rms(err)
            out["recovery_time_s"] = recovery_time(err, [w_ref[k] for k in tail], period)
    assert len(out) == len(SUMMARY_KEYS), sorted(set(out) - set(SUMMARY_KEYS))  # a new key goes into SUMMARY_KEYS
    return out


def recovery_time(err: list[float], w_ref: list[float], period: float) -> float | None:
    """From detection (``err[0]``, rpm, and the reference there, rpm) until the 0.1 s mean
    of |w_true - w_ref| stays within 2 % of |w_ref| (at least 1 rpm) to the end of the run,
    s; None when it does not by the run's last sample."""
    win = max(1, int(round(0.1 / period)))
    ab = [abs(e) for e in err]
    acc = 0.0
    means: list[float] = []
    for n, e in enumerate(ab):
        acc += e - (ab[n - win] if n >= win else 0.0)
        means.append(acc / min(n + 1, win))
    rec: float | None = 0.0
    for n in range(len(means) - 1, -1, -1):
        if means[n] > max(0.02 * abs(w_ref[n]), 1.0):
            rec = (n + 1) * period if n + 1 < len(means) else None
            break
    return rec
