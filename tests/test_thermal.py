"""A warming winding: the core's thermal model (core/thermal.py) against its closed form,
and the default on motors whose copper warms from 25 degC toward 120 degC (R +40 %),
fast (a 4 J/K winding under load, R rising ~1 %/s at the start) and with the model's
heat capacity 30 % off. Lockstep runs through the same core as the daemon; the plant's own
thermal model (hw/plant.py) is the truth."""

from __future__ import annotations

import math

import pytest

from hw.params import MotorParams
from smofc.experiments.robustness import PROFILES, warming_sets
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario, set_key
from smofc_daemon.core.config import CoreConfig, ThermalModelConfig
from smofc_daemon.core.core import ControlCore
from smofc_daemon.core.thermal import WindingTemperature

pytestmark = pytest.mark.lockstep

R0 = MotorParams().R
FAST = "warming, 4 J/K (told)"


def run(scenario: str, preset: str | None = None, **sets):
    sc = load_scenario(scenario, preset=preset)
    for k, v in sets.items():
        sc = set_key(sc, k, str(v))
    return simulate(sc)


def test_the_winding_model_is_the_first_order_solution():
    """Constant current through R(T) = R0 (1 + alpha dT): C ddT/dt = i^2 R0 - dT (1/R_th -
    i^2 R0 alpha), an exponential to dT_ss = i^2 R0 / (1/R_th - i^2 R0 alpha). Forward Euler
    at 2 ms against a 96 s time constant: within 0.05 K over 300 s (the Euler error of one
    step, h/2tau of the rise, accumulates to ~1e-5 of it)."""
    cfg = ThermalModelConfig()
    w, i, h = WindingTemperature(cfg), 3.0, 0.002
    rate = (1.0 / cfg.R_th - i * i * R0 * cfg.alpha) / cfg.C_th
    dT_ss = i * i * R0 / cfg.C_th / rate
    for k in range(1, int(300 / h) + 1):
        w.update(i, R0 * w.factor, h)
        if k % 25000 == 0:
            t = k * h
            assert w.T - cfg.T_amb == pytest.approx(dT_ss * (1.0 - math.exp(-rate * t)), abs=0.05), t
    assert 100.0 < w.T < 130.0  # ~3 A is the winding's 120 degC: the rows of the robustness grid
    assert w.factor == pytest.approx(1.0 + cfg.alpha * (w.T - cfg.T_amb))


def test_a_stop_cools_the_winding_exactly_and_a_restart_keeps_the_heat():
    """ControlCore.take_winding (the node's restart after SAFE_STOP): the new core starts at
    the old winding's temperature less its exact decay at 0 V, and its R follows."""
    old = ControlCore(CoreConfig())
    old.thermal.T = 95.0
    old.t_last = 40.0
    new = ControlCore(CoreConfig())
    new.take_winding(old, 50.0)
    cfg = ThermalModelConfig()
    T = cfg.T_amb + 70.0 * math.exp(-10.0 / (cfg.R_th * cfg.C_th))
    assert new.thermal.T == pytest.approx(T, rel=1e-12)
    assert new.rls.R == pytest.approx(R0 * (1.0 + cfg.alpha * (T - cfg.T_amb)), rel=1e-12)
    assert new.rls.Ra == R0  # what is learnt is R at ambient: the heat does not move it


@pytest.mark.slow
@pytest.mark.parametrize("profile", list(PROFILES))
def test_a_fast_warming_winding_raises_no_alarm_on_any_profile(profile):
    """A 4 J/K winding (the core told so) under the profile's heaviest load (robustness.py
    WARMING_LOAD_*), 100 s from 25 degC (two of its ~46 s time constants): R rises ~1 %/s
    at first and by up to +40 %. The issue's requirement: zero false alarms and the
    estimate's RMS within 1.5x that of the same motor held at ambient (its core told so:
    the thermal model off; 40 s of it, a steady state); the in-use R within 2 % of the
    true one at the end (its error biases the estimate dR i / Kb: 2 % at 3 A is ~9 rpm,
    the CUSUM's allowance is crossed past that)."""
    sets = {**warming_sets(FAST, profile), **PROFILES[profile], "duration_s": 100}
    warm = run("fault-free", **sets)
    cold = run("fault-free", **{**sets, "plant.thermal.enabled": "false", "thermal.enabled": "false",
                                "duration_s": 40})
    s, c = warm.summary, cold.summary
    rise = s["R_true_final"] / R0 - 1.0
    assert rise > (0.3 if profile != "reversal" else 0.15), rise  # the run does warm the winding (to ~120 degC)
    assert s["detections"] == 0 and c["detections"] == 0, (s["detections"], c["detections"])
    assert s["estimate_rms_rpm"] <= 1.5 * c["estimate_rms_rpm"], (s["estimate_rms_rpm"], c["estimate_rms_rpm"])
    assert warm.signals["R"][-1] == pytest.approx(s["R_true_final"], rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["warming, C_th 20 % under the model's", "warming, R_th 10 % over the model's"])
def test_a_winding_off_the_model_is_learnt_not_alarmed(case):
    """The model's C_th 20 % high (it under-predicts the warming rate) or its R_th 10 % low
    (it under-predicts the steady temperature, ~10 K at 3 A): the identifier, bounded at
    0.1 %/s, learns the rest into R_amb. 200 s on the ramp and the trapezoid (R +35 %):
    zero false alarms; on the trapezoid, whose speeds split R from Kb, the in-use R within
    2 % of the truth at the end (at the ramp's one operating point only R i + Kb w is
    identified: R there may sit a few % off along that line, the estimate does not)."""
    for profile in ("ramp_hold", "trapezoid"):
        r = run("fault-free", **{**warming_sets(case, profile), **PROFILES[profile], "duration_s": 200})
        assert r.summary["detections"] == 0, (profile, r.summary["detections"])
        assert r.summary["estimate_rms_rpm"] < 6.0, (profile, r.summary["estimate_rms_rpm"])
        if profile == "trapezoid":
            assert r.signals["R"][-1] == pytest.approx(r.summary["R_true_final"], rel=0.02), profile


@pytest.mark.slow
def test_on_a_warm_winding_faults_are_detected_and_the_estimate_keeps_following_the_heat():
    """The 4 J/K winding, faults at 60 s (R ~+30 %, still rising). The abrupt disconnect:
    detected within 2 samples, and on the estimate for the 90 s after it (the winding
    still warming, R in use following it without the sensor) the true speed stays within
    5 % of the reference (the native stack's bound on the estimate, tests/test_daemon.py).
    The incipient fault: detected, within 1.5x its delay on the same motor held at ambient
    (the issue's factor for the estimate's error; measured 3.31 s against 2.77 s, 3.14 s
    with the model-gap widening off: the cost of a warming winding)."""
    sets = {**warming_sets(FAST, "ramp_hold"), "fault.at_s": 60.0}
    ab = run("abrupt", **sets, duration_s=150)
    s = ab.summary
    assert s["false_alarms"] == 0 and s["detection_delay_s"] is not None and s["detection_delay_s"] <= 0.004 + 1e-9
    g = ab.signals
    after = [k for k, t in enumerate(g["t"]) if t >= 61.0]
    assert max(abs(g["w_true"][k] - g["w_ref"][k]) for k in after) <= 0.05 * 100.0
    assert g["R"][-1] > 1.05 * g["R"][after[0]]  # R in use kept rising on the estimate
    assert g["R"][-1] == pytest.approx(s["R_true_final"], rel=0.02)
    inc = run("incipient", **sets, duration_s=70).summary
    cold = run("incipient", **{**sets, "plant.thermal.enabled": "false", "thermal.enabled": "false"},
               duration_s=70).summary
    assert inc["false_alarms"] == 0 and inc["detection_delay_s"] is not None
    assert inc["detection_delay_s"] <= 1.5 * cold["detection_delay_s"], (
        inc["detection_delay_s"],
        cold["detection_delay_s"],
    )


@pytest.mark.slow
def test_the_paper_preset_alarms_on_the_warming_winding():
    """The contrast: the paper's fixed model on the same fast-warming run raises false alarms
    (a test the default passes must be one that can fail)."""
    sets = {**warming_sets(FAST, "ramp_hold"), "duration_s": 60}
    assert run("fault-free", "paper", **sets).summary["detections"] > 0
