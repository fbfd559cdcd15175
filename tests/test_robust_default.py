"""The default configuration is the robust one: no false alarm on a motor that
is not the nominal one, and it still detects. Lockstep runs of the built-in defaults (no
key given) through the same core as the daemon.

The grid is the section 1 (one plant error at a time, each on every built-in
reference profile): R -20 % / +30 % (a copper winding ~75 K warmer), Kb = Kt +-5 %,
J -30 % / +50 %, B x0.5 / x3, Coulomb and static friction +-50 %, a 0.07 N m load step
(30 % of the torque at the amplifier's 4 A). Zero false alarms is the requirement; the
paper preset on the same runs is the contrast (it must show false alarms, or the grid
would not test anything)."""

from __future__ import annotations

import pytest

from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario, set_key

from smofc.experiments.robustness import PLANT_ERRORS, PROFILES

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

PLANTS = {k: v for k, v in PLANT_ERRORS.items() if k != "nominal"}


def run(scenario: str, preset: str | None = None, **sets):
    sc = load_scenario(scenario, preset=preset)
    for k, v in sets.items():
        sc = set_key(sc, k, str(v))
    return simulate(sc).summary


@pytest.mark.parametrize("plant", list(PLANTS))
def test_no_false_alarm_on_a_motor_that_is_not_the_nominal_one(plant):
    """20 s of every profile with this plant error: no detection at all (the default)."""
    bad = {}
    for prof, ps in PROFILES.items():
        s = run("fault-free", duration_s=20, **PLANTS[plant], **ps)
        if s["detections"] or not s["finite"]:
            bad[prof] = s["detections"]
    assert not bad, f"{plant}: false detections by profile {bad}"


def test_the_grid_has_teeth_the_paper_preset_fails_it():
    """The same runs with the paper's configuration do raise false alarms (R +30 % on the
    ramp, K +5 % and J +50 % on the reversal): a grid the default passes is not empty."""
    rev = PROFILES["reversal"]
    assert run("fault-free", "paper", duration_s=20, **PLANTS["R +30 %"])["detections"] > 0
    assert run("fault-free", "paper", duration_s=20, **PLANTS["Kb=Kt +5 %"], **rev)["detections"] > 0
    assert run("fault-free", "paper", duration_s=20, **PLANTS["J +50 %"], **rev)["detections"] > 0


def test_a_disconnected_sensor_is_detected_within_two_samples():
    s = run("abrupt")
    assert s["false_alarms"] == 0 and s["detection_delay_s"] is not None
    assert s["detection_delay_s"] <= 2 * 0.002 + 1e-9


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_incipient_fault_is_detected_no_later_than_by_the_paper_detector(seed):
    """Sf 0.3, U 1 rpm/s at 5 s on the nominal plant: detected, no false alarm before it,
    and no later than the paper preset's threshold detector on the same run (
    both on the 2 ms sample grid). The paper's own first crossing is noise-assisted (its
    ideal delay is 4.08 s), so this is the strict form of the comparison."""
    s = run("incipient", seed=seed)
    p = run("incipient", "paper", seed=seed)
    assert s["false_alarms"] == 0 and s["detection_delay_s"] is not None
    assert s["detection_delay_s"] <= p["detection_delay_s"] + 1e-9, (s["detection_delay_s"], p["detection_delay_s"])


@pytest.mark.parametrize("seed", [1, 2])
def test_the_incipient_fault_is_detected_in_at_most_0_6x_the_paper_detectors_delay(seed):
    """The trade-off target on the same run: the default against the paper's
    detector (a threshold on the raw residual) at its best, the lowest level without a
    false alarm over the grid with the current-transient bound it needs (16 rpm/A): 6 rpm
    (docs/robustness-report: 5 rpm raises two), everything else the default: <= 0.6x its
    delay."""
    s = run("incipient", seed=seed)
    thr = run("incipient", seed=seed, **{"fdi.detector": "threshold", "fdi.residual_filter_s": 0.0,
                                         "fdi.current_transient_rpm_per_a": 16.0, "fdi.threshold_rpm": 6.0})
    assert s["false_alarms"] == 0 and thr["false_alarms"] == 0
    assert s["detection_delay_s"] <= 0.6 * thr["detection_delay_s"], (s["detection_delay_s"], thr["detection_delay_s"])


@pytest.mark.parametrize("part, plant, profile", [
    # the raw residual's noise peaks (3.8 rpm) on the load step's transient: the low-pass
    # keeps them inside the allowance
    ({"fdi.residual_filter_s": 0.0}, "load step 0.07 N m", "ramp_hold"),
    # the staircase holds 25 rpm through the commissioning: R and Kb are not split, the
    # in-use Kb then follows the identified one at 0.1 %/s and only the gap term bounds it
    ({"fdi.model_gap_gain": 0.0}, "Kb=Kt -5 %", "staircase"),
    # the current's fast part bounds an unremoved R error's transient
    ({"fdi.current_transient_rpm_per_a": 0.0}, "R +30 %", "trapezoid"),
])
def test_each_part_of_the_robust_evaluation_is_needed(part, plant, profile):
    """The default with one part of its residual evaluation switched off raises false
    alarms where the default raises none (the grid test above): each part has a reason."""
    assert run("fault-free", duration_s=20, **PLANT_ERRORS[plant], **PROFILES[profile])["detections"] == 0
    assert run("fault-free", duration_s=20, **PLANT_ERRORS[plant], **PROFILES[profile], **part)["detections"] > 0


def test_intermittent_bursts_are_one_detection_each():
    """The built-in intermittent fault (30 rpm bursts): one detection per burst whose gap
    before it exceeds the re-admission time, none between. Re-admission waits for the
    low-passed residual to fall from the burst's M back inside the CUSUM's allowance nu,
    tau ln(M / nu), then fdi.readmit_s: a burst sooner than that after the last one finds
    the feedback still on the estimate (no second detection)."""
    import math
    import random

    from hw.faults import FAULT_KINDS, Context

    s = run("intermittent", duration_s=12)
    sc = load_scenario("intermittent")
    spec = sc.fault.spec()
    f = sc.core.fdi
    t_readmit = f.readmit_s + f.residual_filter_s * math.log(spec.params["magnitude_rpm"] / f.cusum_drift_rpm)
    reading = FAULT_KINDS["intermittent"].make(spec, Context(random.Random(0), 0, 0.0))
    t, bursts, on, last_end, gaps = 0.0, 0, False, None, []
    while t < 12.0:
        now = reading(t, 0.0) != 0.0 if t >= spec.start else False
        if now and not on:
            gap = math.inf if last_end is None else t - last_end
            gaps.append(gap)
            bursts += gap > t_readmit
        if on and not now:
            last_end = t
        on = now
        t += 0.002
    # the seed's gaps are far from the re-admission time (a well-posed count)
    assert all(g > 1.5 * t_readmit or g < 0.5 * t_readmit for g in gaps), (gaps, t_readmit)
    assert len(gaps) > bursts >= 2  # a merged burst is in the run: the rule is exercised
    assert s["detections"] == bursts and s["false_alarms"] == 0, (s["detections"], bursts)


def test_bad_values_of_the_new_keys_are_one_line_exit_2(tmp_path):
    from tests.support.common import assert_one_line_error, run_cli

    for args, needle in [(["--set", "fdi.instant_factor=0.5"], "fdi.instant_factor: 0.5 is not allowed"),
                         (["--set", "fdi.s_deadband_ma=-1"], "fdi.s_deadband_ma: -1"),
                         (["--set", "rls.max_rate_per_s=0"], "rls.max_rate_per_s: 0"),
                         (["--set", "rls.tracking_forgetting=2"], "rls.tracking_forgetting: 2"),
                         (["--set", "fdi.threshold_mode=magic"], "fdi.threshold_mode: 'magic'"),
                         (["--set", "fdi.residual_filter_s=-0.1"], "fdi.residual_filter_s: -0.1"),
                         (["--set", "fdi.model_gap_gain=-1"], "fdi.model_gap_gain: -1"),
                         (["--preset", "best"], "preset: 'best' is not allowed (allowed: one of robust, paper)"),
                         (["--set", "preset=paper"], "preset: is set at load")]:
        r = run_cli(["sim", "fault-free", *args, "--out", str(tmp_path / "x")])
        assert_one_line_error(r, needle)
    r = run_cli(["run", "--preset", "best", "--can-channel", "nobody"])
    assert_one_line_error(r, "preset: 'best' is not allowed")


def test_the_shipped_paper_config_and_the_cli_flag_give_the_paper_preset():
    """configs/paper.yaml and `core: {preset: paper}` load the paper's settings; keys the
    file gives still win over the preset; the built-in default is the robust preset."""
    from smofc_common.config import from_dict, load
    from smofc_daemon.daemon.config import DaemonConfig
    from tests.support.common import ROOT

    paper = load(DaemonConfig, ROOT / "configs/paper.yaml").core
    assert paper.preset == "paper" and paper.fdi.policy == "paper" and not paper.rls.enabled
    assert paper.fdi.threshold_mode == "absolute" and paper.fdi.detector == "threshold"
    mixed = from_dict(DaemonConfig, {"core": {"preset": "paper", "fdi": {"threshold_rpm": 12.0}}}).core
    assert mixed.fdi.threshold_rpm == 12.0 and mixed.fdi.policy == "paper"
    default = load(DaemonConfig, None).core
    assert default.preset == "robust" and default.rls.enabled and default.fdi.detector == "cusum"
    assert load(DaemonConfig, ROOT / "configs/default.yaml").core == default
