"""``smofc experiment robustness``: the default and the paper preset on motors that are not
the nominal one.

1. A grid of plant errors x reference profiles: false alarms per hour of fault-free
   running, and the detection delay of an abrupt disconnect and of the incipient fault
   (Sf 0.3, U 1 rpm/s), for both configurations; heat maps.
2. The trade-off of each detector: false-alarm rate over the fault-free grid against the
   incipient delay on the nominal plant, as the paper detector's threshold or our CUSUM
   allowance moves (an ROC-style curve; the same runs for both).

The false-alarm rates carry a one-sided 95 % Poisson upper bound from the simulated hours
actually run (0 alarms in T hours: 3.0 / T per hour).
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from hw.params import MotorParams
from smofc.experiments.runner import Job, run_all
from smofc.sweep.engine import Engine
from smofc.sweep.stats import poisson_upper

#: one plant error at a time (the grid tests/test_robust_default.py runs)
PLANT_ERRORS: dict[str, dict[str, object]] = {
    "nominal": {},
    "R -20 %": {"plant.r_scale": 0.8}, "R +30 %": {"plant.r_scale": 1.3},
    "Kb=Kt -5 %": {"plant.k_scale": 0.95}, "Kb=Kt +5 %": {"plant.k_scale": 1.05},
    "J -30 %": {"plant.j_scale": 0.7}, "J +50 %": {"plant.j_scale": 1.5},
    "B x0.5": {"plant.b_scale": 0.5}, "B x3": {"plant.b_scale": 3.0},
    "friction -50 %": {"plant.friction.Tc": 0.01, "plant.friction.Ts": 0.013},
    "friction +50 %": {"plant.friction.Tc": 0.03, "plant.friction.Ts": 0.039},
    "load step 0.07 N m": {"plant.loads": "[{kind: step, at_s: 8, magnitude: 0.07}]"},
}
#: every built-in reference profile; the reversal at 1,000 rpm/s between +-500 rpm
PROFILES: dict[str, dict[str, object]] = {
    "ramp_hold": {}, "step": {"reference.profile": "step"}, "trapezoid": {"reference.profile": "trapezoid"},
    "reversal": {"reference.profile": "reversal", "reference.speed_rpm": 500, "reference.accel_rpm_s": 1000,
                 "reference.hold_s": 2},
    "sine": {"reference.profile": "sine"}, "staircase": {"reference.profile": "staircase"},
}
#: a warming winding (the plant's thermal model, hw/plant.py ThermalParams) from 25 degC
#: under a load that makes the motor work: the heaviest each profile carries inside the
#: amplifier's 4 A (0.17 N m: ~3.1 A, R +40 % at its steady state; the reversal's
#: accelerations take 1.1 A of their own, so 0.13 N m there). One row per thermal case: the
#: nominal winding as the core's model has it; a 4 J/K winding the core is told of (R
#: rising ~1 %/s at first); and the model's heat capacity and thermal resistance off by
#: what the default holds (scripts/warming_winding.py: C_th -20 % .. +30 %, R_th +-10 %;
#: past that, 3 A of continuous load raises false alarms), the error left to the
#: identifier. Fault-free for WARMING_FAR_S; the faults at WARMING_FAULT_AT_S, the winding warm.
WARMING: dict[str, dict[str, object]] = {
    "warming, 12 J/K (the model's)": {},
    "warming, 4 J/K (told)": {"plant.thermal.C_th": 4.0, "thermal.C_th": 4.0},
    "warming, C_th 20 % under the model's": {"plant.thermal.C_th": 9.6},
    "warming, R_th 10 % over the model's": {"plant.thermal.R_th": 8.8},
}
WARMING_LOAD_N_M = {"reversal": 0.13}
WARMING_LOAD_DEFAULT_N_M = 0.17
WARMING_FAR_S = 300.0
WARMING_FAULT_AT_S = 120.0


def warming_sets(row: str, profile: str) -> dict[str, object]:
    """The plant keys of a warming row on a profile: its thermal case and the profile's load."""
    load = WARMING_LOAD_N_M.get(profile, WARMING_LOAD_DEFAULT_N_M)
    return {**WARMING[row], "plant.loads": f"[{{kind: step, at_s: 0, magnitude: {load}}}]"}


CONFIGS = {"default": "robust", "paper": "paper"}
#: the trade-off: detector -> (preset, fixed keys, the key that moves, its values). All
#: but the paper preset share the default's identification, adaptive threshold and
#: policy; the paper's detector is a threshold on the raw residual, the default a CUSUM on
#: the low-passed one. The threshold on the low-passed residual shows what the filter
#: alone gives.
THRESHOLD_RAW = "threshold on the raw residual (the paper's detector)"
#: the paper's detector with the current-transient bound it needs on the load steps
#: (the default's 8 rpm/A is tuned for the CUSUM on the low-passed residual)
THRESHOLD_RAW_OWN = "threshold on the raw residual, current_transient_rpm_per_a 16"
OURS = "CUSUM on the low-passed residual (the default)"
SWEEPS = {
    THRESHOLD_RAW: ("robust", {"fdi.detector": "threshold", "fdi.residual_filter_s": 0.0}, "fdi.threshold_rpm",
                    (5.0, 6.0, 7.0, 8.0, 10.0, 12.0)),
    THRESHOLD_RAW_OWN: ("robust", {"fdi.detector": "threshold", "fdi.residual_filter_s": 0.0,
                                   "fdi.current_transient_rpm_per_a": 16.0}, "fdi.threshold_rpm",
                        (5.0, 6.0, 7.0, 8.0, 10.0)),
    "threshold on the low-passed residual": ("robust", {"fdi.detector": "threshold"}, "fdi.threshold_rpm",
                                             (1.5, 2.0, 3.0, 4.0, 6.0)),
    OURS: ("robust", {}, "fdi.cusum_drift_rpm", (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)),
    "paper preset": ("paper", {}, "fdi.threshold_rpm", (8.0, 12.0, 16.0)),
}


@dataclass(frozen=True)
class Plan:
    plants: tuple = tuple(PLANT_ERRORS)
    profiles: tuple = tuple(PROFILES)
    far_s: float = 60.0  #: fault-free seconds per grid cell
    sweep_far_s: float = 20.0  #: fault-free seconds per grid cell in the trade-off
    seeds: tuple = (1, 2, 3, 4, 5)  #: incipient runs of the trade-off
    warming: tuple = tuple(WARMING)  #: the grid's warming rows (not in the trade-off: 20 s do not warm)

    @property
    def rows(self) -> tuple:
        return self.plants + self.warming


QUICK = Plan(plants=("nominal", "R +30 %", "J +50 %"), profiles=("ramp_hold", "reversal"), far_s=20.0,
             sweep_far_s=10.0, seeds=(1,), warming=())


def _sets(*dicts, **extra) -> tuple[tuple[str, str], ...]:
    out = {}
    for d in dicts:
        out.update(d)
    out.update(extra)
    return tuple((k, str(v)) for k, v in out.items())


#: the grid's fault runs: (duration with the scenario's own fault time, s after a fault
#: moved to WARMING_FAULT_AT_S)
FAULT_RUNS = {"abrupt": (14.0, 4.0), "incipient": (15.0, 10.0)}


def grid_jobs(plan: Plan) -> list[Job]:
    jobs = []
    for cfg, preset in CONFIGS.items():
        for p in plan.rows:
            for r in plan.profiles:
                if p in WARMING:
                    base, far, at = (warming_sets(p, r), PROFILES[r]), WARMING_FAR_S, WARMING_FAULT_AT_S
                else:
                    base, far, at = (PLANT_ERRORS[p], PROFILES[r]), plan.far_s, None
                jobs.append(Job(f"grid/{cfg}/{p}/{r}/far", "fault-free", _sets(*base, duration_s=far), preset=preset))
                for kind, (duration, after) in FAULT_RUNS.items():
                    when = {} if at is None else {"fault.at_s": at}
                    dur = duration if at is None else at + after
                    jobs.append(Job(f"grid/{cfg}/{p}/{r}/{kind}", kind, _sets(*base, when, duration_s=dur),
                                    preset=preset))
    return jobs


def sweep_jobs(plan: Plan) -> list[Job]:
    jobs = []
    for name, (preset, fixed, key, values) in SWEEPS.items():
        for v in values:
            for p in plan.plants:
                for r in plan.profiles:
                    jobs.append(Job(f"sweep/{name}/{v}/far/{p}/{r}", "fault-free",
                                    _sets(PLANT_ERRORS[p], PROFILES[r], fixed, {key: v}, duration_s=plan.sweep_far_s),
                                    preset=preset))
            for s in plan.seeds:
                jobs.append(Job(f"sweep/{name}/{v}/inc/{s}", "incipient", _sets(fixed, {key: v}, seed=s),
                                preset=preset))
    return jobs


def analyse(plan: Plan, grid: dict, sweep: dict) -> dict:
    cells: dict = {}
    for cfg in CONFIGS:
        for p in plan.rows:
            for r in plan.profiles:
                far = grid[f"grid/{cfg}/{p}/{r}/far"].summary
                ab = grid[f"grid/{cfg}/{p}/{r}/abrupt"].summary
                inc = grid[f"grid/{cfg}/{p}/{r}/incipient"].summary
                cells[f"{cfg}/{p}/{r}"] = {
                    "false_alarms": far["detections"], "hours": far["sim_seconds"] / 3600.0,
                    "false_alarms_per_hour": far["detections"] / (far["sim_seconds"] / 3600.0),
                    "estimate_rms_rpm": far["estimate_rms_rpm"], "R_true_end_ohm": far["R_true_final"],
                    "abrupt_delay_s": ab["detection_delay_s"], "abrupt_false_alarms": ab["false_alarms"],
                    "incipient_delay_s": inc["detection_delay_s"], "incipient_false_alarms": inc["false_alarms"]}
    totals = {}
    for cfg in CONFIGS:
        mine = [v for k, v in cells.items() if k.startswith(cfg + "/")]
        n, hours = sum(c["false_alarms"] for c in mine), sum(c["hours"] for c in mine)
        totals[cfg] = {"false_alarms": n, "hours": hours, "per_hour": n / hours,
                       "per_hour_upper95": poisson_upper(n, hours),
                       "abrupt_within_2_samples": sum(1 for c in mine if c["abrupt_delay_s"] is not None
                                                      and c["abrupt_delay_s"] <= 0.004 + 1e-9),
                       "incipient_detected": sum(1 for c in mine if c["incipient_delay_s"] is not None),
                       "cells": len(mine)}
    curves = {}
    for name, (_, _, key, values) in SWEEPS.items():
        pts = []
        for v in values:
            far = [o.summary for k, o in sweep.items() if k.startswith(f"sweep/{name}/{v}/far/")]
            inc = [o.summary["detection_delay_s"] for k, o in sweep.items() if k.startswith(f"sweep/{name}/{v}/inc/")]
            n, hours = sum(s["detections"] for s in far), sum(s["sim_seconds"] for s in far) / 3600.0
            pts.append({key: v, "false_alarms": n, "hours": hours, "per_hour": n / hours,
                        "per_hour_upper95": poisson_upper(n, hours),
                        "incipient_delay_mean_s": statistics.fmean(d for d in inc if d is not None)
                        if any(d is not None for d in inc) else None,
                        "incipient_missed": sum(1 for d in inc if d is None)})
        curves[name] = pts
    return {"cells": cells, "totals": totals, "curves": curves, "at_zero_false_alarms": at_zero(curves)}


def at_zero(curves: dict) -> dict:
    """Per detector, its fastest incipient detection among the settings with no false alarm
    over the fault-free grid; and ours against the paper's detector (<= 0.6x)."""
    best = {}
    for name, pts in curves.items():
        ok = [p for p in pts if p["false_alarms"] == 0 and p["incipient_missed"] == 0]
        best[name] = min(ok, key=lambda p: p["incipient_delay_mean_s"]) if ok else None
    mine = best.get(OURS)
    # against the paper's detector at its best: the faster of its two tunings
    raw = [best[n] for n in (THRESHOLD_RAW, THRESHOLD_RAW_OWN) if best.get(n)]
    theirs = min(raw, key=lambda p: p["incipient_delay_mean_s"]) if raw else None
    ratio = (mine["incipient_delay_mean_s"] / theirs["incipient_delay_mean_s"]) if mine and theirs else None
    return {"best": best, "ratio_ours_to_threshold": ratio}


def figures(out: Path, plan: Plan, res: dict) -> list[str]:
    import numpy as np

    from smofc.experiments.figures import pyplot

    plt = pyplot()

    names = []
    for metric, label, fname in (
        ("false_alarms_per_hour", "false alarms per hour", "fig_robustness_false_alarms.png"),
        ("incipient_delay_s", "incipient detection delay (s)", "fig_robustness_incipient.png"),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(12, 0.45 * len(plan.rows) + 2.0), constrained_layout=True)
        for ax, cfg in zip(axes, CONFIGS):
            m = np.array([[res["cells"][f"{cfg}/{p}/{r}"][metric] if res["cells"][f"{cfg}/{p}/{r}"][metric] is not None
                           else np.nan for r in plan.profiles] for p in plan.rows], dtype=float)
            im = ax.imshow(m, aspect="auto", cmap="Reds" if metric.startswith("false") else "viridis")
            ax.set_xticks(range(len(plan.profiles)), plan.profiles, rotation=30, fontsize=8)
            ax.set_yticks(range(len(plan.rows)), plan.rows, fontsize=8)
            for i in range(m.shape[0]):
                for j in range(m.shape[1]):
                    ax.text(j, i, "miss" if np.isnan(m[i, j]) else f"{m[i, j]:.3g}", ha="center", va="center",
                            fontsize=7)
            ax.set_title(f"{cfg}: {label}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        names.append(fname)
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    for name, pts in res["curves"].items():
        key = SWEEPS[name][2]
        xs = [p["per_hour"] for p in pts]
        ys = [p["incipient_delay_mean_s"] if p["incipient_delay_mean_s"] is not None else np.nan for p in pts]
        ax.plot(xs, ys, "o-", label=name)
        for p, x, y in zip(pts, xs, ys):
            ax.annotate(f"{p[key]:g}", (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("false alarms per hour over the fault-free grid")
    ax.set_ylabel("incipient delay, Sf 0.3 (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(out / "fig_tradeoff.png", dpi=110)
    plt.close(fig)
    names.append("fig_tradeoff.png")
    return names


def _s(x: float | None) -> str:
    return "missed" if x is None else f"{x:.3f}"


def report(plan: Plan, res: dict, figs: list[str], wall: float) -> str:
    t = res["totals"]
    lines = [
        "# Robustness: the default against the paper preset",
        "",
        f"Regenerated by `smofc experiment robustness --out DIR` in {wall:.0f} s. Lockstep runs: "
        f"{len(plan.plants)} plant errors (one at a time) x {len(plan.profiles)} reference profiles, each "
        f"{plan.far_s:g} s fault-free, an abrupt disconnect at 10 s and the incipient fault (Sf 0.3, U 1 rpm/s) "
        f"at 5 s; and {len(plan.warming)} warming windings (from 25 degC under "
        f"{WARMING_LOAD_DEFAULT_N_M:g} N m, {WARMING_LOAD_N_M['reversal']:g} on the reversal) on every profile, "
        f"{WARMING_FAR_S:g} s fault-free and the faults at {WARMING_FAULT_AT_S:g} s, the winding warm.",
        "",
        "| configuration | false alarms | simulated hours | per hour (95 % upper bound) | abrupt within 2 samples | "
        "incipient detected |",
        "|---|---|---|---|---|---|",
    ]
    for cfg, v in t.items():
        lines.append(f"| {cfg} | {v['false_alarms']} | {v['hours']:.2f} | {v['per_hour']:.1f} "
                     f"({v['per_hour_upper95']:.2f}) | {v['abrupt_within_2_samples']} of {v['cells']} | "
                     f"{v['incipient_detected']} of {v['cells']} |")
    if plan.warming:
        r0 = MotorParams().R
        lines += ["", "## A warming winding", "",
                  "Each run from 25 degC; R at the end of the fault-free run against R at ambient; the "
                  "faults on the winding warmed for "
                  f"{WARMING_FAULT_AT_S:g} s. The estimate's RMS error is the fault-free run's, after its settle.", "",
                  "| case | profile | R at the end | default: false alarms | estimate RMS (rpm) | abrupt delay (s) | "
                  "incipient delay (s) | paper: false alarms |", "|---|---|---|---|---|---|---|---|"]
        for w in plan.warming:
            for r in plan.profiles:
                c, cp = res["cells"][f"default/{w}/{r}"], res["cells"][f"paper/{w}/{r}"]
                lines.append(f"| {w} | {r} | {100 * (c['R_true_end_ohm'] / r0 - 1):+.0f} % | {c['false_alarms']} | "
                             f"{c['estimate_rms_rpm']:.2f} | {_s(c['abrupt_delay_s'])} "
                             f"| {_s(c['incipient_delay_s'])} | {cp['false_alarms']} |")
    lines += ["", f"![false alarms]({figs[0]})", "", f"![incipient delay]({figs[1]})", "",
              "## Trade-off: false-alarm rate against incipient delay", "",
              f"Each point: the fault-free grid at {plan.sweep_far_s:g} s a cell, and the incipient fault on the "
              f"nominal plant, seeds {', '.join(map(str, plan.seeds))}.", "",
              "| detector | setting | false alarms / h (95 % upper) | incipient delay, mean (s) | missed |",
              "|---|---|---|---|---|"]
    for name, pts in res["curves"].items():
        key = SWEEPS[name][2]
        for p in pts:
            d = p["incipient_delay_mean_s"]
            lines.append(f"| {name} | {key} = {p[key]:g} | {p['per_hour']:.1f} ({p['per_hour_upper95']:.2f}) | "
                         f"{'-' if d is None else f'{d:.2f}'} | {p['incipient_missed']} |")
    z = res["at_zero_false_alarms"]
    lines += ["", "At zero false alarms over the grid, each detector's fastest setting:", "",
              "| detector | setting | incipient delay, mean (s) |", "|---|---|---|"]
    for name, p in z["best"].items():
        key = SWEEPS[name][2]
        lines.append(f"| {name} | " + ("none without a false alarm | - |" if p is None else
                                       f"{key} = {p[key]:g} | {p['incipient_delay_mean_s']:.2f} |"))
    if z["ratio_ours_to_threshold"] is not None:
        lines += ["", "Ours against the paper's detector (the faster of its two tunings) at zero false alarms: "
                      f"**{z['ratio_ours_to_threshold']:.2f}x** the delay."]
    lines += ["", f"![trade-off]({figs[2]})", ""]
    return "\n".join(lines)


def run(out: Path, plan: Plan = Plan(), workers: int | None = None, scheduler: str | None = None) -> dict:
    """Both sweeps on one Dask LocalCluster of ``workers`` processes (default: every core),
    or on the cluster at ``scheduler``."""
    t0 = time.monotonic()
    with Engine(workers=workers, scheduler=scheduler) as engine:
        out.mkdir(parents=True, exist_ok=True)
        grid = run_all(grid_jobs(plan), "robustness grid", engine)
        sweep = run_all(sweep_jobs(plan), "detector trade-off", engine)
    res = analyse(plan, grid, sweep)
    figs = figures(out, plan, res)
    wall = time.monotonic() - t0
    res["wall_seconds"] = wall
    (out / "robustness.json").write_text(json.dumps(res, indent=1))
    (out / "robustness.md").write_text(report(plan, res, figs, wall))
    return res
