"""Run a scenario in lockstep: hw's plant and sensors, then the control core, per sample.

The same code as the real-time stack on both sides of the bus: hw.drive_io.DriveIO
(plant, encoder, current ADC, fault stage) and smofc_daemon.core.ControlCore; only the
bus and the clock are left out. The command reaches the plant ``command_delay_us``
after the sample, as it does over the bus. Deterministic for a seed.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hw.drive_io import DriveIO
from smofc_daemon.core.core import RECORD, ControlCore
from smofc_daemon.core.fdi import MODE_NAMES
from smofc.sim import steps
from smofc.sim.scenario import Scenario

#: the columns of a run: sample time, the control core's per-tick record (rpm, A, V) and
#: the plant's true speed (rpm)
SIGNALS = ("t", *RECORD, "w_true")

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
#: the summary keys that measure the machine rather than the run (they differ between two
#: runs of the same parameters)
TIMING_KEYS = ("wall_seconds", "realtime_factor")


@dataclass
class Result:
    scenario: Scenario
    signals: dict[str, list[float]]
    events: list
    summary: dict = field(default_factory=dict)


def simulate(sc: Scenario, sink=None) -> Result:
    """Run ``sc``; ``sink(k, t, out, sm)`` is called per sample if given (e.g. Rerun):
    the sample's index and time (s), the core's CoreOutput and the drive's sample."""
    drive_cfg = sc.drive_config()
    io = DriveIO(drive_cfg)
    core = ControlCore(sc.core)
    spec = sc.fault.spec()
    if spec is not None:
        io.faults.schedule(spec)
    h = sc.period
    n = int(round(sc.duration_s / h))
    sub = drive_cfg.plant.substep_us * 1e-6
    delay = round(sc.command_delay_us * 1e-6 / sub) * sub
    plant = io.plant
    # one flat list of the records' floats: no container per tick survives the tick (a
    # list of tuples would keep the garbage collector busy, measured 5 % of the run; floats
    # are not tracked), and extending it costs half what an array("d")'s conversions do
    rows: list[float] = []
    truth: list[float] = []
    wall0 = time.perf_counter()
    steps.run(io, core, n, h, delay, sc.r_drift, sc.duration_s, rows, truth, sink)
    wall = time.perf_counter() - wall0
    done = len(truth)
    cols = np.array(rows, dtype=np.float64).reshape(done, len(RECORD)).T
    sig = {"t": [k * h for k in range(done)]}
    sig.update(zip(RECORD, cols.tolist()))
    sig["w_true"] = truth
    res = Result(sc, sig, list(core.events))
    res.summary = summarise(sc, sig, res.events, wall, finite=done == n)
    if core.electrical_identified is not None:
        res.summary["rls_R_final"], res.summary["rls_Kb_final"] = core.electrical_identified
    res.summary["R_true_final"] = plant.R  # ohm: scaled, warmed, drifted
    if core.thermal is not None:
        res.summary["winding_T_final"] = core.thermal.T  # degC, the core's model
    return res


def _rms(xs):
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else None


def summarise(sc: Scenario, sig, events, wall: float, finite: bool = True) -> dict:
    t = sig["t"]
    fault_at = sc.fault.at_s if sc.fault.kind not in ("none", "clear") else None
    detections = [e for e in events if e.kind == "detection"]
    after = [e for e in detections if fault_at is not None and e.t >= fault_at]
    before = [e for e in detections if fault_at is None or e.t < fault_at]
    settled = [k for k, tk in enumerate(t) if tk >= sc.settle_s]
    healthy_end = fault_at if fault_at is not None else float("inf")
    est = [sig["w_hat"][k] - sig["w_true"][k] for k in settled if t[k] < healthy_end]
    trk = [sig["w_true"][k] - sig["w_ref"][k] for k in settled]
    out = dict.fromkeys(SUMMARY_KEYS)
    out |= {
        "scenario": sc.name,
        "fault_kind": sc.fault.kind,
        "fault_at_s": fault_at,
        "detected_at_s": after[0].t if after else None,
        "detection_delay_s": (after[0].t - fault_at) if after else None,
        "detections": len(detections),
        "readmissions": sum(1 for e in events if e.kind == "readmission"),
        "false_alarms": len(before),
        "estimate_rms_rpm": _rms(est),
        "tracking_rms_rpm": _rms(trk),
        "max_speed_error_rpm": max((abs(x) for x in trk), default=None),
        "sim_seconds": len(t) * sc.period,
        "wall_seconds": wall,
        "realtime_factor": (len(t) * sc.period / wall) if wall > 0 else None,
        "finite": finite,
    }
    if fault_at is not None:
        post = [k for k, tk in enumerate(t) if tk >= fault_at]
        ref = max(abs(sig["w_ref"][post[0]]), 1e-9) if post else 1.0
        dev = [sig["w_true"][k] - sig["w_ref"][k] for k in post]
        out["post_fault_peak_deviation_rpm"] = max((abs(x) for x in dev), default=None)
        out["post_fault_min_true_over_ref"] = (
            min((sig["w_true"][k] / ref for k in post), default=None) if ref > 1e-6 else None
        )
        det = after[0].t if after else None
        if det is not None:
            tail = [k for k, tk in enumerate(t) if tk >= det]
            out["tracking_rms_after_detection_rpm"] = _rms([sig["w_true"][k] - sig["w_ref"][k] for k in tail])
            # recovery: from detection until the 0.1 s mean of |w_true - w_ref| stays
            # within 2 % of |w_ref| (at least 1 rpm) to the end of the run
            win = max(1, int(round(0.1 / sc.period)))
            err = [abs(sig["w_true"][k] - sig["w_ref"][k]) for k in tail]
            band = [max(0.02 * abs(sig["w_ref"][k]), 1.0) for k in tail]
            acc, rec = 0.0, 0.0
            means = []
            for n, e in enumerate(err):
                acc += e - (err[n - win] if n >= win else 0.0)
                means.append(acc / min(n + 1, win))
            for n in range(len(means) - 1, -1, -1):
                if means[n] > band[n]:
                    rec = (n + 1) * sc.period if n + 1 < len(means) else None
                    break
            out["recovery_time_s"] = rec
    assert len(out) == len(SUMMARY_KEYS), sorted(set(out) - set(SUMMARY_KEYS))  # a new key goes into SUMMARY_KEYS
    return out


def write_outputs(res: Result, out_dir: str | Path) -> None:
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    sig = res.signals
    cols = SIGNALS
    with open(d / "signals.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(len(sig["t"])):
            w.writerow([f"{sig[c][k]:.6g}" if c != "mode" else MODE_NAMES[int(sig[c][k])] for c in cols])
    summary = dict(res.summary)
    summary["events"] = [asdict(e) for e in res.events]
    (d / "summary.json").write_text(json.dumps(summary, indent=2))
