"""Detection/switching logic, the cascades' signs, and the reference profiles."""

from __future__ import annotations

import dataclasses
import math

import pytest

from smofc_daemon.core.config import ControllerConfig, FdiConfig, ModelParams, ReferenceConfig
from smofc_daemon.core.controllers import ItsmCascade, PiCascade, SmcCascade, current_step_gain, period_scaling
from smofc_daemon.core.fdi import ESTIMATED, SENSOR, FaultDetector
from smofc_daemon.core.reference import Reference

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

H = 0.002


def feed(det: FaultDetector, residuals, w_ref=100.0):
    modes = []
    for k, r in enumerate(residuals):
        det.update(k, k * H, H, 100.0 + r, 100.0, w_ref)
        modes.append(det.mode)
    return modes


def test_paper_policy_follows_the_residual_sample_by_sample():
    det = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0, threshold_rpm=4.0, threshold_mode="absolute", detector="threshold", policy="paper"
        )
    )
    modes = feed(det, [3.9, 4.1, 3.9, 4.1, 4.2, 3.0])
    assert modes == [SENSOR, ESTIMATED, SENSOR, ESTIMATED, ESTIMATED, SENSOR]
    kinds = [e.kind for e in det.events]
    assert kinds == ["detection", "readmission", "detection", "readmission"]
    e = det.events[0]
    assert (
        e.tick == 1
        and e.t == pytest.approx(0.002)
        and e.residual_rpm == pytest.approx(4.1)
        and "threshold 4.00" in e.reason
    )


def test_robust_policy_debounces_holds_and_readmits():
    cfg = FdiConfig(
        residual_filter_s=0.0,
        threshold_rpm=4.0,
        threshold_mode="absolute",
        detector="threshold",
        policy="robust",
        debounce_s=0.01,
        hysteresis=0.5,
        readmit_s=0.1,
        instant_factor=None,
    )
    det = FaultDetector(cfg)
    # a 4-sample spike (8 ms < 10 ms debounce) is ignored
    assert feed(det, [5.0] * 4 + [0.0])[-1] == SENSOR and not det.events
    det = FaultDetector(cfg)
    modes = feed(det, [5.0] * 6 + [3.0] * 100 + [1.0] * 60)
    assert modes[5] == ESTIMATED  # 6th sample: 10 ms of alarm
    assert all(m == ESTIMATED for m in modes[5:106])  # 3 rpm is above the 2 rpm hysteresis level
    k_back = modes.index(SENSOR, 6)
    assert k_back == 106 + 50  # 0.1 s below 2 rpm
    assert [e.kind for e in det.events] == ["detection", "readmission"]


def test_latch_needs_an_operator_clear():
    det = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0,
            threshold_rpm=4.0,
            threshold_mode="absolute",
            detector="threshold",
            policy="robust",
            debounce_s=0.0,
            latch=True,
        )
    )
    assert feed(det, [5.0] + [0.0] * 2000)[-1] == ESTIMATED
    assert det.clear_refusal() == ""  # the residual is back at 0: the sensor may return
    ev = det.clear(2001, 4.002)
    assert det.mode == SENSOR and ev.kind == "clear"


def test_a_clear_is_refused_while_the_residual_says_the_sensor_is_bad():
    """Latched on a 5 rpm residual (threshold 4, hysteresis 0.5): while it stays at 3 rpm
    (above the 2 rpm re-admission level, below the threshold: no alarm) a clear is
    refused; at 1 rpm it is accepted."""
    det = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0,
            threshold_rpm=4.0,
            threshold_mode="absolute",
            detector="threshold",
            policy="robust",
            debounce_s=0.0,
            hysteresis=0.5,
            latch=True,
        )
    )
    assert feed(det, [5.0] + [3.0] * 10)[-1] == ESTIMATED
    assert "re-admitted below 2.00 rpm" in det.clear_refusal()
    feed(det, [1.0])
    assert det.clear_refusal() == "" and det.mode == ESTIMATED
    assert det.clear(12, 0.024).kind == "clear" and det.mode == SENSOR


def test_relative_threshold_has_a_floor():
    det = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0,
            threshold_mode="relative",
            detector="threshold",
            policy="paper",
            threshold_percent=8.0,
            threshold_floor_rpm=4.0,
        )
    )
    assert det.threshold(100.0) == pytest.approx(8.0)
    assert det.threshold(-500.0) == pytest.approx(40.0)
    assert det.threshold(10.0) == pytest.approx(4.0)


def test_cusum_accumulates_a_small_persistent_residual():
    """3 rpm forever is never above an 8 rpm threshold; the CUSUM (nu 2, H 1 rpm s)
    alarms after (1 rpm s)/(3 - 2 rpm) = 1 s."""
    thr = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0, threshold_rpm=8.0, threshold_mode="absolute", detector="threshold", policy="paper"
        )
    )
    cus = FaultDetector(
        FdiConfig(
            residual_filter_s=0.0,
            threshold_rpm=8.0,
            threshold_mode="absolute",
            detector="cusum",
            cusum_drift_rpm=2.0,
            cusum_h_rpm_s=1.0,
            policy="paper",
        )
    )
    assert ESTIMATED not in feed(thr, [3.0] * 1000)
    modes = feed(cus, [3.0] * 1000)
    k = modes.index(ESTIMATED)
    assert k * H == pytest.approx(1.0, abs=2 * H)


def test_the_detectors_evaluate_the_low_passed_residual_and_the_instant_alarm_the_raw_one():
    """A 10 rpm step of the residual reaches an 8 rpm threshold through the 0.1 s
    low-pass after -tau ln(1 - 8/10) = 0.161 s; a 40 rpm one (5 base thresholds) alarms the
    CUSUM at its first sample through the instant alarm on the raw residual."""
    thr = FaultDetector(FdiConfig(residual_filter_s=0.1, threshold_rpm=8.0, threshold_mode="absolute",
                                  detector="threshold", policy="paper"))
    k = feed(thr, [10.0] * 200).index(ESTIMATED)
    assert k * H == pytest.approx(-0.1 * math.log(1 - 0.8), abs=2 * H)
    cus = FaultDetector(FdiConfig(residual_filter_s=0.1, threshold_rpm=8.0, threshold_mode="absolute", detector="cusum",
                                  policy="robust", instant_factor=4.0))
    assert feed(cus, [40.0])[0] == ESTIMATED


def test_a_growing_fault_is_not_readmitted_when_the_observer_is_thrown_off():
    """The default detector on a residual of 3 rpm (a fault caught and still there): the
    sensor stays out even while |i_hat - i| jumps to 60 mA for 0.15 s (the switch, a late
    sample on a bus), which widens the threshold by 45 rpm; re-admission compares with the
    allowance without that widening. Then the fault goes and the sensor comes back."""
    det = FaultDetector(FdiConfig())
    k = 0

    def run(n, r, s_obs=0.0):
        nonlocal k
        for _ in range(n):
            det.update(k, k * H, H, 100.0 + r, 100.0, 100.0, s_obs=s_obs, i_meas=0.3)
            k += 1
        return det.mode

    assert run(500, 0.0) == SENSOR
    assert run(500, 3.0) == ESTIMATED
    assert run(75, 3.0, s_obs=0.06) == ESTIMATED and det.threshold_rpm > 40.0
    assert run(500, 3.0) == ESTIMATED
    assert [e.kind for e in det.events] == ["detection"]
    assert run(1000, 0.0) == SENSOR and det.events[-1].kind == "readmission"


def ideal_loop(cascade, load: float, w_ref_fn, duration=3.0):
    """Speed loop only: eq. (2) with i = i_ref (ideal current loop), constant load torque."""
    m = cascade.m
    w, out = 0.0, []
    for k in range(int(duration / H)):
        t = k * H
        w_ref, dw_ref = w_ref_fn(t)
        cascade.output(w_ref, dw_ref, w, 0.0)
        i = cascade.i_ref
        cascade.update()
        for _ in range(20):
            w += H / 20 * ((m.Kt / m.J) * i - (m.B / m.J) * w - load / m.J)
        out.append((t, w_ref, w, cascade))
    return out


def test_itsm_speed_loop_signs_and_load_absorption():
    """Below the reference the current reference is positive; with a constant load the
    STA integral k22 Int(sign sigma) converges to Delta/J and the error to zero."""
    m = ModelParams()
    c = ItsmCascade(m, ControllerConfig(), H)
    c.output(10.0, 0.0, 5.0, 0.0)
    assert c.i_ref > 0 and c.sigma_w > 0
    c2 = ItsmCascade(m, ControllerConfig(), H)
    c2.output(5.0, 0.0, 10.0, 0.0)
    assert c2.i_ref < 0
    load = 0.03
    run = ideal_loop(ItsmCascade(m, ControllerConfig(), H), load, lambda t: (10.0, 0.0), 4.0)
    cas = run[-1][3]
    assert abs(run[-1][2] - 10.0) < 0.01  # rad/s
    assert cas.cfg.speed.k22 * cas.I_sw == pytest.approx(load / m.J, rel=0.05)


@pytest.mark.parametrize("cls", [ItsmCascade, PiCascade, SmcCascade])
def test_every_cascade_tracks_a_ramp_and_saturates_cleanly(cls):
    m = ModelParams()
    ramp = lambda t: (min(t, 1.0) * 10.0, 10.0 if t < 1.0 else 0.0)  # noqa: E731
    run = ideal_loop(cls(m, ControllerConfig(), H), 0.01, ramp, 3.0)
    assert abs(run[-1][2] - 10.0) < (0.5 if cls is SmcCascade else 0.05)  # SMC: boundary-layer offset
    # a huge step saturates i_ref at i_max; the integrals do not wind up past it
    c = cls(m, ControllerConfig(), H)
    for _ in range(500):
        c.output(1000.0, 0.0, 0.0, 0.0)
        c.update()
    assert c.i_ref == pytest.approx(m.max_current_a)
    assert abs(c.v) <= m.max_voltage_v


@pytest.mark.parametrize("kind", ["itsm", "pi", "smc"])
def test_full_cascade_on_the_plant_current_follows_its_reference(kind):
    """Eq. (1)-(2) (hw.plant, friction and ripple off, a 0.02 N m load): the current
    loop holds i at i_ref and the speed loop holds w at 100 rpm. Tolerances: 20 mA
    (the steady current is 0.33 A) and 0.5 rpm (SMC: its boundary layer leaves an
    offset, 3 rpm)."""
    from hw.plant import Plant
    from hw.params import FrictionParams, LoadEvent, PlantParams

    plant = Plant(PlantParams(friction=FrictionParams(Tc=0.0, Ts=0.0), ripple=[],
                              loads=[LoadEvent(kind="step", magnitude=0.02)]))
    m = ModelParams(command_delay_s=0.0)
    c = {"itsm": ItsmCascade, "pi": PiCascade, "smc": SmcCascade}[kind](m, ControllerConfig(kind=kind), H)
    w_ref = 100 / (60 / (2 * math.pi))
    for _ in range(int(3.0 / H)):
        st = plant.state
        v = c.output(w_ref, 0.0, st.w, st.i)
        c.update()
        plant.advance(v, H)
    st = plant.state
    assert abs(st.i - c.i_ref) < 0.02
    assert abs(st.w - w_ref) * 60 / (2 * math.pi) < (3.0 if kind == "smc" else 0.5)


@pytest.mark.parametrize("kind", ["itsm", "pi"])
def test_at_ten_times_the_design_period_the_current_loop_settles_instead_of_alternating(kind):
    """At a 20 ms period (the SocketCAN guest's; 10x the 2 ms the gains are drawn for, 2x
    the winding's L/R of 10 ms) on the plant of the test above: the current loop's gains
    scaled to move i each sample as at 2 ms (controllers.period_scaling). Unscaled, a
    sample moves i by more than twice its error: i - i_ref changes sign every sample
    (ITSM, 1.00 of them) or grows (PI: the speed swung -40..220 rpm). Bounds: sign changes
    in under half the samples (an alternating loop has all of them); the speed within 10 %
    of 100 rpm (the stack's tracking promise, tests/test_daemon.py) for ITSM, whose speed
    loop's super-twisting terms limit-cycle at this period (+-5 %), and 0.5 rpm for PI as
    at 2 ms."""
    from hw.plant import Plant
    from hw.params import FrictionParams, LoadEvent, PlantParams

    h = 0.02
    plant = Plant(PlantParams(friction=FrictionParams(Tc=0.0, Ts=0.0), ripple=[],
                              loads=[LoadEvent(kind="step", magnitude=0.02)]))
    m = ModelParams(command_delay_s=0.0)
    c = {"itsm": ItsmCascade, "pi": PiCascade}[kind](m, ControllerConfig(kind=kind), h)
    w_ref = 100 / (60 / (2 * math.pi))
    err, rpm = [], []
    for k in range(int(6.0 / h)):
        st = plant.state
        v = c.output(w_ref, 0.0, st.w, st.i)
        if k * h > 4.0:
            err.append(c.i_ref - st.i)
            rpm.append(st.w * 60 / (2 * math.pi))
        c.update()
        plant.advance(v, h)
    changes = sum(1 for a, b in zip(err, err[1:]) if a * b < 0) / (len(err) - 1)
    assert changes < 0.5, changes
    assert max(abs(x - 100.0) for x in rpm) < (10.0 if kind == "itsm" else 0.5), (min(rpm), max(rpm))


def test_period_scaling_is_none_at_the_design_period_and_restores_its_per_sample_gain_beyond():
    """At or below design_period_s the gains act as written (factors exactly 1.0: results
    at 2 ms bit-identical to an unscaled cascade); at 20 ms a correction term's per-sample
    effect on i, g(h) ku, is the one it has at 2 ms, g(h_d)."""
    m, cfg = ModelParams(), ControllerConfig()
    assert period_scaling(m, cfg, 0.002) == (1.0, 1.0) and period_scaling(m, cfg, 0.001) == (1.0, 1.0)
    ku, ki = period_scaling(m, cfg, 0.02)
    assert current_step_gain(m, 0.02) * ku == pytest.approx(current_step_gain(m, 0.002), rel=1e-12)
    assert ki == pytest.approx(0.1) and ku == pytest.approx(0.2108, abs=1e-3)
    # the exact step of the winding's lag: h for h << L/R, L/R for h >> L/R
    assert current_step_gain(m, 1e-6) == pytest.approx(1e-6, rel=1e-3)
    assert current_step_gain(m, 1.0) == pytest.approx(m.L / m.R, rel=1e-9)


def test_reference_profiles_and_their_derivatives():
    for prof in ("ramp_hold", "trapezoid", "reversal", "sine"):
        ref = Reference(ReferenceConfig(profile=prof, speed_rpm=500.0 if prof == "reversal" else 100.0))
        for t in (0.3, 1.1, 2.7, 5.2, 7.9):
            w1, d1 = ref(t)
            w2, _ = ref(t + 1e-5)
            assert (w2 - w1) / 1e-5 == pytest.approx(d1, rel=1e-3, abs=1e-6)
    rev = Reference(ReferenceConfig(profile="reversal", speed_rpm=500.0, accel_rpm_s=1000.0, hold_s=2.0))
    rpm = 60 / (2 * math.pi)
    assert rev(0.5)[0] * rpm == pytest.approx(500.0)
    # up in 0.5 s, hold 2 s, reverse in 1 s (1000 rpm at 1000 rpm/s), hold 2 s, ...
    assert rev(3.0)[0] * rpm == pytest.approx(0.0, abs=1e-6) and rev(3.0)[1] * rpm == pytest.approx(-1000.0)
    assert rev(4.0)[0] * rpm == pytest.approx(-500.0)
    assert rev(6.0)[1] * rpm == pytest.approx(1000.0)
    st = Reference(ReferenceConfig(profile="staircase", speed_rpm=100.0, steps=4, hold_s=1.0))
    assert [round(st(t)[0] * rpm) for t in (0.5, 1.5, 3.5, 4.5, 7.5)] == [25, 50, 100, 75, 0]


def _saturate_then_release(kind: str, w_first_rpm: float, seconds: float):
    """The cascade on eq. (1)-(2) (hw.plant, friction, ripple and warming off): ``seconds`` at
    ``w_first_rpm``, then a step to 1,000 rpm for 2 s. Returns (cascade, integrals after
    1.5 s, integrals at the release, speeds after the release in rpm)."""
    from hw.plant import Plant
    from hw.params import FrictionParams, PlantParams, ThermalParams

    plant = Plant(PlantParams(friction=FrictionParams(Tc=0.0, Ts=0.0), ripple=[], thermal=ThermalParams(enabled=False)))
    m = ModelParams(command_delay_s=0.0)
    c = {"itsm": ItsmCascade, "pi": PiCascade}[kind](m, ControllerConfig(kind=kind), H)
    names = ("I_ew", "I_sw", "I_ei", "I_si") if kind == "itsm" else ("I_w", "I_i")
    rad = 2 * math.pi / 60
    early = after = None
    speeds = []
    for k in range(int((seconds + 2.0) / H)):
        t = k * H
        w_ref = (w_first_rpm if t < seconds else 1000.0) * rad
        st = plant.state
        v = c.output(w_ref, 0.0, st.w, st.i)
        c.update()
        plant.advance(v, H)
        if k == int(1.5 / H):
            early = {n: getattr(c, n) for n in names}
        if k == int(seconds / H) - 1:
            after = {n: getattr(c, n) for n in names}
        if t >= seconds:
            speeds.append(plant.state.w / rad)
    return c, early, after, speeds


@pytest.mark.parametrize("kind", ["itsm", "pi"])
def test_anti_windup_every_integral_holds_through_a_long_saturation_and_the_release_does_not_overshoot(kind):
    """5 s asking for 5,000 rpm, beyond the ~3,700 rpm the motor reaches at 24 V: the speed
    loop sits at i_max and, once the back-EMF has risen (3,100 rpm, ~0.9 s; within 1 %
    of the 3,650 rpm top speed 5 mechanical time constants of 0.17 s later), the current
    loop at v_max. Conditional integration holds each integral that would push its
    saturated output further, so each ends the 5 s where it stood at 1.5 s (to 1 % of
    its own size), and the step down to 1,000 rpm then undershoots no more than twice
    the same step taken from a steady 3,000 rpm with no saturation before it, plus 10 rpm
    (two encoder counts' worth of noise), and is within 5 % of 1,000 rpm 2 s later.
    Without anti-windup every integral grows through the 5 s and the motor is still at
    its top speed 2 s after the release (measured: 3,646 rpm, for both cascades).
    The bound is loose for ITSM on purpose: its current-limited 2,000 rpm step itself
    undershoots by ~430 rpm from a clean start (the terminal attractor meets the
    current limit), 750 after the saturation, where the current loop's STA integral,
    held through the saturation, releases with the value it had when the back-EMF
    took the voltage to its limit; PI undershoots by ~10 rpm either way."""
    c, early, after, speeds = _saturate_then_release(kind, 5000.0, 5.0)
    assert max(speeds[: int(0.1 / H)]) > 3000.0  # it was saturated up there
    for name, v in after.items():
        assert abs(v - early[name]) <= 0.01 * max(abs(early[name]), 1e-3) + H, (name, early[name], v)
    _c, _e, _a, clean = _saturate_then_release(kind, 3000.0, 5.0)
    undershoot = 1000.0 - min(speeds)
    undershoot_clean = 1000.0 - min(clean)
    assert undershoot <= 2.0 * max(undershoot_clean, 0.0) + 10.0, (undershoot, undershoot_clean)
    assert abs(speeds[-1] - 1000.0) < 50.0


class _Audit:
    """An FdiConfig that records which keys are read."""

    def __init__(self, cfg):
        object.__setattr__(self, "_cfg", cfg)
        object.__setattr__(self, "read", set())

    def __getattr__(self, name):
        self.read.add(name)
        return getattr(self._cfg, name)


@pytest.mark.parametrize("mode", ["absolute", "relative", "adaptive"])
@pytest.mark.parametrize("detector", ["threshold", "cusum"])
@pytest.mark.parametrize("policy", ["paper", "robust"])
def test_each_part_of_the_detector_reads_only_its_own_keys(mode, detector, policy):
    """Threshold model, detector and policy are registered parts with their own keys
    (fdi.py KEYS): run through a detection, a re-admission and a clear, the detector reads
    no key but the chosen parts' and the shared ones; every FdiConfig key is one part's
    or shared, none two parts'."""
    from smofc_daemon.core import fdi

    parts = [*fdi.THRESHOLD_MODELS.values(), *fdi.DETECTORS.values(), *fdi.POLICIES.values()]
    owned = [k for p in parts for k in p.KEYS]
    chooser = {"threshold_mode", "detector", "policy"}
    assert len(owned) == len(set(owned)) and not set(owned) & set(fdi.SHARED_KEYS)
    assert set(owned) | set(fdi.SHARED_KEYS) | chooser == {f.name for f in dataclasses.fields(FdiConfig)}
    audit = _Audit(FdiConfig(threshold_mode=mode, detector=detector, policy=policy))
    det = FaultDetector(audit)
    for k, e in enumerate([0.0] * 200 + [60.0] * 200 + [0.0] * 400):
        det.update(k, k * 0.002, 0.002, 100.0 + e, 100.0, 100.0, s_obs=0.02, i_meas=0.3)
    assert [ev.kind for ev in det.events][:2] == ["detection", "readmission"], det.events
    det.mode = ESTIMATED
    det.clear(800, 1.6)
    allowed = (set(fdi.THRESHOLD_MODELS[mode].KEYS) | set(fdi.DETECTORS[detector].KEYS)
               | set(fdi.POLICIES[policy].KEYS) | set(fdi.SHARED_KEYS) | chooser)
    assert audit.read <= allowed, audit.read - allowed
