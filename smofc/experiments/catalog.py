"""What ``smofc experiment paper`` runs, and the paper's numbers (its Sec. IV, transcribed in PAPER below).

All runs are the built-in lockstep scenarios (smofc/sim/scenario.py) with the
default plant, its winding held at ambient (PAPER_PLANT), and the ``paper`` preset: 500 Hz,
5 mA current noise, 40,000 counts/rev,
8 rpm threshold, paper policy and threshold detector unless a job says otherwise. U, the incipient fault's
lost constant, is calibrated once per run of the command (:func:`calibration_jobs`).
"""

from __future__ import annotations

from smofc.experiments.runner import Job

#: every job of the reproduction runs the paper's configuration (the default is robust)
PRESET = "paper"

#: the numbers to reproduce, paper Sec. IV
PAPER = {
    "dd_sf03_thr8_s": 4.2,
    "dd_sf03_thr12_s": 5.6,
    "dd_sf07_r120_s": 3.25,
    "incipient_transient_rpm": 80.0,
    "fit": {"a": -0.506, "b": -2.345, "c": 4.871},  # Dd = a Sf^2 + b Sf + c, Sf in [0.3, 1.3]
}

#: the paper's Fig. 13 range; 11 slopes, 10 seeds each (at least that)
SLOPES = tuple(round(0.3 + 0.1 * n, 1) for n in range(11))
SEEDS = tuple(range(1, 11))
#: the calibration target: Dd(Sf = 0.3, 8 rpm) = 4.2 s, searched over U in rpm/s
U_BRACKET = (0.05, 3.0)
DETECTORS = {
    "paper": (("fdi.detector", "threshold"),),
    "cusum": (("fdi.detector", "cusum"),),
}


#: the paper's plant is eq. (1)-(2) with R constant (its drift case imposes its own): the
#: winding's warming (hw/plant.py ThermalParams, on by default) is left out of every job
PAPER_PLANT = (("plant.thermal.enabled", "false"),)


def _s(*pairs) -> tuple[tuple[str, str], ...]:
    return PAPER_PLANT + tuple((k, str(v)) for k, v in pairs)


def incipient(
    slope: float,
    u: float,
    seed: int,
    detector: str = "paper",
    thr: float = 8.0,
    duration: float | None = None,
    extra: tuple = (),
) -> tuple[tuple[str, str], ...]:
    # long enough for the slowest case: ideal Dd = ln(1 + thr Sf/U)/Sf, plus margin
    import math

    dd = math.log(1.0 + thr * slope / max(u, 1e-6)) / slope
    dur = duration or min(5.0 + 2.0 * dd + 3.0, 60.0)
    return _s(("fault.slope", slope), ("fault.u", u), ("seed", seed), ("fdi.threshold_rpm", thr),
              ("duration_s", dur)) + DETECTORS[detector] + tuple(extra)


def calibration_jobs(u: float, seeds=SEEDS) -> list[Job]:
    return [Job(f"cal/{u:.5f}/{s}", "incipient", incipient(0.3, u, s), preset=PRESET) for s in seeds]


def sweep_jobs(u: float, slopes=SLOPES, seeds=SEEDS) -> list[Job]:
    return [Job(f"sweep/{det}/{sf}/{s}", "incipient", incipient(sf, u, s, det), preset=PRESET)
            for det in DETECTORS for sf in slopes for s in seeds]


def false_alarm_jobs(hours: float, chunk_s: float = 900.0) -> list[Job]:
    """Fault-free ramp-and-hold at 100 rpm, cut into chunks (one per core at a time),
    each with its own seed; the same chunks for both detectors."""
    n = max(1, int(round(hours * 3600.0 / chunk_s)))
    dur = hours * 3600.0 / n
    return [Job(f"far/{det}/{c}", "fault-free", _s(("duration_s", dur), ("seed", 1000 + c)) + DETECTORS[det],
                preset=PRESET)
            for det in DETECTORS for c in range(n)]


def experiment_jobs(u: float) -> list[Job]:
    """Experiments 1-6 (one seed each, signals kept for figures and recordings)."""
    J = lambda key, scen, *pairs: Job(key, scen, _s(*pairs), keep_signals=True, preset=PRESET)  # noqa: E731
    jobs = [
        # 1. abrupt: disconnected at 10 s while ramping (0 -> 100 rpm over 15 s), Fig. 2 / 8
        J("abrupt", "abrupt", ("reference.ramp_s", 15.0), ("duration_s", 20.0)),
        # 2. incipient Sf 0.3 at 5 s, thresholds 8 / 12 / 4, and a noisy speed sensor, Fig. 9
        J("incipient_thr8", "incipient", ("fault.u", u), ("duration_s", 15.0)),
        J("incipient_thr12", "incipient", ("fault.u", u), ("fdi.threshold_rpm", 12.0), ("duration_s", 17.0)),
        J("incipient_thr4", "incipient", ("fault.u", u), ("fdi.threshold_rpm", 4.0), ("duration_s", 15.0)),
        J(
            "incipient_thr4_robust",
            "incipient",
            ("fault.u", u),
            ("fdi.threshold_rpm", 4.0),
            ("fdi.policy", "robust"),
            ("duration_s", 15.0),
        ),
        J("incipient_noisy", "incipient", ("fault.u", u), ("sensors.speed_noise_rms_rpm", 2.0), ("duration_s", 15.0)),
        J(
            "incipient_noisy_robust",
            "incipient",
            ("fault.u", u),
            ("sensors.speed_noise_rms_rpm", 2.0),
            ("fdi.policy", "robust"),
            ("duration_s", 15.0),
        ),
        # 3. incipient Sf 0.7 with the true R 20 % above the model, without / with online R, Fig. 11
        J(
            "r120_fixed",
            "incipient",
            ("fault.slope", 0.7),
            ("fault.u", u),
            ("plant.r_scale", 1.2),
            ("duration_s", 15.0),
        ),
        J(
            "r120_rls",
            "incipient",
            ("fault.slope", 0.7),
            ("fault.u", u),
            ("plant.r_scale", 1.2),
            ("rls.enabled", "true"),
            ("rls.commissioning_s", 3.0),
            ("duration_s", 15.0),
        ),
        # 4. intermittent faults, Fig. 4 / 12
        J("intermittent", "intermittent"),
        # 5. reversal -500 <-> +500 rpm, Fig. 7
        J("reversal", "reversal"),
        # drift robustness (ours): R +30 % over 60 s, fixed model vs online identification
        J("drift_fixed", "drift", ("rls.enabled", "false")),
        J("drift_rls", "drift"),
    ]
    # 6. ITSM against PI and first-order SMC after reconfiguration
    for scen in ("abrupt", "incipient"):
        for kind in ("itsm", "pi", "smc"):
            sets = [("controller.kind", kind)] + ([("fault.u", u)] if scen == "incipient" else [])
            jobs.append(J(f"ctrl/{scen}/{kind}", scen, *sets))
    return jobs
