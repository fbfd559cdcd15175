"""``smofc experiment paper``: run everything, then analyse, draw and write."""

from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from smofc_common.units import RPM_PER_RAD_S
from smofc.experiments import analysis as A
from smofc.experiments import catalog as C
from smofc.experiments.runner import run_all
from smofc.sweep.engine import Engine


@dataclass(frozen=True)
class Plan:
    slopes: tuple = C.SLOPES
    seeds: tuple = C.SEEDS
    far_hours: float = 1.0
    cal_iterations: int = 7
    cal_seeds: tuple = C.SEEDS
    recordings: bool = True


QUICK = Plan(slopes=(0.3, 0.8, 1.3), seeds=(1, 2), far_hours=0.02, cal_iterations=3, cal_seeds=(1, 2), recordings=False)


def calibrate_u(plan: Plan, engine: Engine) -> dict:
    """U such that the paper detector's mean Dd(Sf 0.3, 8 rpm) is 4.2 s: bisection on
    log U (Dd falls as U grows). Returns U and the delays of every step."""
    lo, hi = C.U_BRACKET
    steps = []
    best = None
    for it in range(plan.cal_iterations):
        u = math.sqrt(lo * hi)
        outs = run_all(C.calibration_jobs(u, plan.cal_seeds), f"calibrating U ({it + 1}/{plan.cal_iterations})", engine)
        d = [o.summary["detection_delay_s"] for o in outs.values()]
        dd = statistics.fmean(x if x is not None else math.inf for x in d)
        steps.append({"u_rpm_s": u, "mean_dd_s": dd})
        if best is None or abs(dd - C.PAPER["dd_sf03_thr8_s"]) < abs(best[1] - C.PAPER["dd_sf03_thr8_s"]):
            best = (u, dd)
        if dd > C.PAPER["dd_sf03_thr8_s"]:
            lo = u  # too slow: more U
        else:
            hi = u
    return {"u_rpm_s": best[0], "mean_dd_s": best[1], "target_s": C.PAPER["dd_sf03_thr8_s"], "steps": steps}


def run(out: Path, plan: Plan = Plan(), workers: int | None = None, scheduler: str | None = None) -> dict:
    """Everything on one Dask LocalCluster of ``workers`` processes (default: every core),
    or on the cluster at ``scheduler``."""
    t0 = time.monotonic()
    with Engine(workers=workers, scheduler=scheduler) as engine:
        out.mkdir(parents=True, exist_ok=True)
        cal = calibrate_u(plan, engine)
        u = cal["u_rpm_s"]
        exps = run_all(C.experiment_jobs(u), "experiments 1-6", engine)
        sweep = run_all(C.sweep_jobs(u, plan.slopes, plan.seeds), "delay vs slope (exp. 7)", engine)
        far = run_all(C.false_alarm_jobs(plan.far_hours, chunk_s=min(900.0, plan.far_hours * 3600.0 / 2)),
                      "false alarms, fault-free", engine)
    t_sim = time.monotonic() - t0

    delays = A.delay_rows(sweep, C.DETECTORS, plan.slopes, plan.seeds)
    fits = {det: A.fit_quadratic([r["slope"] for r in delays if r["detector"] == det],
                                 [r["mean_s"] for r in delays if r["detector"] == det]) for det in C.DETECTORS}
    rates = A.far_per_hour(far, C.DETECTORS)
    metrics = experiment_metrics(exps)
    table = paper_table(metrics, delays, fits, rates, cal)
    results = {
        "calibration": cal,
        "paper_table": table,
        "delay_vs_slope": delays,
        "fit": {**fits, "paper_published": C.PAPER["fit"]},
        "false_alarm_rate_per_hour": {d: r["per_hour"] for d, r in rates.items()},
        "false_alarms": rates,
        "experiments": metrics,
        "plan": {"slopes": list(plan.slopes), "seeds": list(plan.seeds), "far_hours": plan.far_hours},
    }
    from smofc.experiments import figures, report

    figs = figures.draw_all(out, exps, delays, fits, C.PAPER["fit"], u)
    if plan.recordings:
        write_recordings(out, exps)
    results["wall_seconds"] = {"simulation": round(t_sim, 1), "total": round(time.monotonic() - t0, 1)}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=float))
    report.write(out / "report.md", results, figs)
    return results


def experiment_metrics(exps: dict) -> dict:
    m: dict = {}
    s = lambda k: exps[k].summary  # noqa: E731
    # 1. abrupt on the ramp
    ab = s("abrupt")
    det = ab["detected_at_s"]
    m["abrupt"] = {
        "detection_delay_samples": None if det is None else round((det - ab["fault_at_s"]) / 0.002),
        "tracking_after_detection": A.tracking_after(exps["abrupt"].signals, det) if det is not None else None,
        "current_tracking_rms_a": A.current_tracking(exps["abrupt"].signals, ab["fault_at_s"]),
        "detections": ab["detections"],
        "false_alarms": ab["false_alarms"],
    }
    # 2. incipient
    for k in ("incipient_thr8", "incipient_thr12", "incipient_thr4", "incipient_thr4_robust", "incipient_noisy",
              "incipient_noisy_robust"):
        x = s(k)
        m[k] = {"detection_delay_s": x["detection_delay_s"], "detections": x["detections"],
                "readmissions": x["readmissions"], "false_alarms": x["false_alarms"],
                "peak_deviation_rpm": x.get("post_fault_peak_deviation_rpm")}
    # 3. +20 % R
    from smofc_daemon.core.config import ModelParams

    mp = ModelParams()
    for k in ("r120_fixed", "r120_rls"):
        x = s(k)
        m[k] = {"detection_delay_s": x["detection_delay_s"], "false_alarms": x["false_alarms"],
                "detections": x["detections"], "rls_R_final": x.get("rls_R_final")}
    # the bias a 20 % error in R puts on the estimate: dR i / Kb at the hold's current
    sig = exps["r120_fixed"].signals
    hold = [i for t, i in zip(sig["t"], sig["i"]) if 3.0 <= t < 5.0]
    i_hold = sum(hold) / len(hold) if hold else float("nan")
    m["r120_fixed"]["i_hold_a"] = i_hold
    m["r120_fixed"]["bias_rpm"] = 0.2 * mp.R * i_hold / mp.Kb * RPM_PER_RAD_S
    m["r120_fixed"]["true_R_ohm"] = 1.2 * mp.R
    # 4. intermittent
    x = s("intermittent")
    n_b = A.bursts(exps["intermittent"].signals)
    m["intermittent"] = {"bursts": n_b, "detections": x["detections"], "readmissions": x["readmissions"],
                         "false_alarms": x["false_alarms"], "tracking_rms_rpm": x["tracking_rms_rpm"],
                         "max_speed_error_rpm": x["max_speed_error_rpm"]}
    # 5. reversal
    x = s("reversal")
    m["reversal"] = {"estimate": A.estimate_error(exps["reversal"].signals, 3.0), "detections": x["detections"],
                     "tracking_rms_rpm": x["tracking_rms_rpm"]}
    # drift (ours)
    for k in ("drift_fixed", "drift_rls"):
        m[k] = {"detections": s(k)["detections"], "rls_R_final": s(k).get("rls_R_final")}
    # 6. controllers
    m["controllers"] = [{"scenario": sc, "controller": kind,
                         **{q: s(f"ctrl/{sc}/{kind}").get(q) for q in
                            ("detection_delay_s", "recovery_time_s", "post_fault_peak_deviation_rpm",
                             "tracking_rms_after_detection_rpm", "tracking_rms_rpm")}}
                        for sc in ("abrupt", "incipient") for kind in ("itsm", "pi", "smc")]
    return m


def paper_table(m: dict, delays: list, fits: dict, rates: dict, cal: dict) -> list[dict]:
    P = C.PAPER
    def mean(det, sf):
        return next((r["mean_s"] for r in delays if r["detector"] == det and abs(r["slope"] - sf) < 1e-9), None)

    ab = m["abrupt"]
    rows = [
        A.row(
            "1 abrupt (Fig. 2, 8)", "detection delay, samples", 0, ab["detection_delay_samples"], "paper: 'immediately'"
        ),
        A.row(
            "1 abrupt (Fig. 2, 8)",
            "max true-speed error after detection, % of reference",
            None,
            (ab["tracking_after_detection"] or {}).get("max_rel_pct"),
            "paper: keeps tracking",
        ),
        A.row(
            "2 incipient Sf 0.3 (Fig. 9a)",
            "Dd at 8 rpm, s (mean of seeds; U calibrated to it)",
            P["dd_sf03_thr8_s"],
            mean("paper", 0.3) if mean("paper", 0.3) is not None else cal["mean_dd_s"],
        ),
        A.row(
            "2 incipient Sf 0.3 (Fig. 9b)",
            "Dd at 12 rpm, s",
            P["dd_sf03_thr12_s"],
            m["incipient_thr12"]["detection_delay_s"],
        ),
        A.row(
            "2 incipient Sf 0.3 (Fig. 9c)",
            "switchings at 4 rpm (paper policy)",
            None,
            m["incipient_thr4"]["detections"],
            "paper: repeated reconfiguration",
        ),
        A.row(
            "2 incipient Sf 0.3",
            "peak true-speed deviation, rpm",
            P["incipient_transient_rpm"],
            m["incipient_thr8"]["peak_deviation_rpm"],
            "see the report: ~80 rpm is not the fault model's",
        ),
        A.row(
            "2 incipient, noisy speed sensor (2 rpm RMS)",
            "Dd at 8 rpm, s",
            None,
            m["incipient_noisy"]["detection_delay_s"],
        ),
        A.row(
            "3 Sf 0.7, R +20 % (Fig. 11)", "Dd, s (online R)", P["dd_sf07_r120_s"], m["r120_rls"]["detection_delay_s"]
        ),
        A.row(
            "3 Sf 0.7, R +20 % (Fig. 11)",
            "Dd, s (fixed model)",
            P["dd_sf07_r120_s"],
            m["r120_fixed"]["detection_delay_s"],
            f"{m['r120_fixed']['false_alarms']} false alarms first: not a delay (the bias exceeds 8 rpm)"
            if m["r120_fixed"]["false_alarms"]
            else "",
        ),
        A.row(
            "3 Sf 0.7, R +20 % (Fig. 11)", "false alarms before the fault (online R)", 0, m["r120_rls"]["false_alarms"]
        ),
        A.row(
            "4 intermittent (Fig. 4, 12)",
            "detections per fault burst",
            1.0,
            m["intermittent"]["detections"] / m["intermittent"]["bursts"] if m["intermittent"]["bursts"] else None,
            "paper: fault-in / fault-out",
        ),
        A.row(
            "5 reversal +-500 rpm (Fig. 7)",
            "estimate error RMS, rpm",
            None,
            m["reversal"]["estimate"]["rms_rpm"],
            "paper: follows the actual speed",
        ),
        A.row("5 reversal +-500 rpm (Fig. 7)", "false alarms", 0, m["reversal"]["detections"]),
    ]
    for x in m["controllers"]:
        rows.append(A.row(f"6 controllers after reconfiguration ({x['scenario']})",
                          f"{x['controller'].upper()}: recovery, s / RMS after detection, rpm", None,
                          f"{_fmt(x['recovery_time_s'])} / {_fmt(x['tracking_rms_after_detection_rpm'])}",
                          "paper: ITSM recovers faster than PI and SMC" if x["controller"] == "itsm" else ""))
    for q, key in (("a", "a"), ("b", "b"), ("c", "c")):
        rows.append(
            A.row("7 Dd vs Sf (Fig. 13)", f"fit {q} of Dd = a Sf^2 + b Sf + c", P["fit"][key], fits["paper"][key])
        )
    for sf in (0.3, 0.8, 1.3):
        rows.append(
            A.row(
                "7 Dd vs Sf (Fig. 13)",
                f"Dd at Sf {sf}, s (paper: its fit)",
                A.eval_fit(P["fit"], sf),
                mean("paper", sf),
            )
        )
    rows.append(A.row("7 false alarms", "threshold detector, per hour fault-free", None, rates["paper"]["per_hour"]))
    rows.append(A.row("7 false alarms", "CUSUM detector, per hour fault-free", None, rates["cusum"]["per_hour"]))
    return rows


def _fmt(v) -> str:
    return "never" if v is None else f"{v:.2f}"


class _Res:
    """The piece of a simulator result that record_simulation reads."""

    def __init__(self, o):
        self.signals, self.events = o.signals, o.events


def write_recordings(out: Path, exps: dict) -> None:
    """One .rrd per experiment run (the same streams as ``smofc sim --rerun save=``)."""
    from smofc_daemon.telemetry.rerun_sink import Spec, record_simulation

    rec = out / "recordings"
    rec.mkdir(exist_ok=True)
    for key, o in exps.items():
        if o.signals is not None:
            record_simulation(_Res(o), Spec("save", str(rec / (key.replace("/", "_") + ".rrd"))))
