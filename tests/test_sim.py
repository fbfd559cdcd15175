"""Closed-loop behaviour in the lockstep simulator (the plant of hw/ + the control core)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from smofc.sim.scenario import set_key
from smofc_daemon.core.fdi import ESTIMATED
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario
from tests.support.common import ROOT, run_cli

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

LOADS = ("[{kind: step, at_s: 6, magnitude: 0.02}, {kind: pulse, at_s: 20, magnitude: -0.02, duration_s: 2}, "
         "{kind: periodic, at_s: 0, magnitude: 0.005, period_s: 0.7}]")


def sim(name: str, preset: str | None = None, **sets):
    sc = load_scenario(name, preset=preset)
    for k, v in sets.items():
        sc = set_key(sc, k.replace("__", "."), str(v))
    sc.validate("")
    return simulate(sc)


def test_fault_free_estimate_accuracy_with_the_default_noise():
    """100 rpm, 5 mA current noise (drive default): estimate RMS < 1 rpm (the issue)."""
    r = sim("fault-free")
    assert r.summary["estimate_rms_rpm"] < 1.0
    assert r.summary["detections"] == 0
    assert r.summary["tracking_rms_rpm"] < 1.0


@pytest.mark.parametrize("policy", ["paper", "robust"])
def test_no_false_alarm_in_60_s_of_reversals_and_load_events(policy):
    """+-500 rpm at 1000 rpm/s, load steps, pulses and a periodic load, noise on, 8 rpm."""
    r = sim("reversal", duration_s=60, plant__loads=LOADS, fdi__policy=policy)
    assert r.summary["finite"]
    assert r.summary["detections"] == 0, r.events[:3]
    # and the estimate follows the speed through the reversals (Fig. 7)
    assert r.summary["estimate_rms_rpm"] < 2.0


def test_abrupt_disconnect_is_detected_within_two_samples_and_tracked_on_the_estimate():
    r = sim("abrupt")
    s = r.summary
    assert s["detected_at_s"] is not None and s["detected_at_s"] - 10.0 <= 2 * 0.002 + 1e-9
    assert s["false_alarms"] == 0
    assert s["post_fault_min_true_over_ref"] > 0.95  # dip below 5 % of the reference
    assert s["tracking_rms_after_detection_rpm"] < 2.0
    modes = r.signals["mode"]
    k10 = int(10.0 / 0.002)
    assert all(m == ESTIMATED for m in modes[k10 + 2:])


@pytest.mark.parametrize("period", [0.001, 0.0005])
def test_the_same_core_runs_at_1_and_2_khz(period):
    """The period is configuration (1 kHz and 2 kHz): gains in continuous time,
    observer and controllers discretised with the configured step. Same criteria as at
    500 Hz: detection within 2 samples, dip under 5 % of the reference."""
    r = sim("abrupt", period_s=period, duration_s=14)
    s = r.summary
    assert len(r.signals["mode"]) == round(14 / period)
    assert s["detected_at_s"] is not None and s["detected_at_s"] - 10.0 <= 2 * period + 1e-9
    assert s["false_alarms"] == 0
    assert s["post_fault_min_true_over_ref"] > 0.95
    assert s["estimate_rms_rpm"] < 1.0


def test_incipient_paper_policy_chatters_at_4_rpm_and_robust_does_not():
    paper = sim("incipient", "paper", fdi__threshold_rpm=4)
    robust = sim("incipient", "paper", fdi__threshold_rpm=4, fdi__policy="robust")
    assert paper.summary["detections"] >= 3  # repeated reconfiguration (Fig. 9c)
    assert robust.summary["detections"] == 1
    assert paper.summary["false_alarms"] == robust.summary["false_alarms"] == 0


def test_incipient_delays_grow_with_the_threshold_and_cusum_is_earlier():
    d8 = sim("incipient", "paper").summary["detection_delay_s"]
    d12 = sim("incipient", "paper", fdi__threshold_rpm=12).summary["detection_delay_s"]
    dc = sim("incipient", "paper", fdi__detector="cusum").summary["detection_delay_s"]
    assert d8 is not None and d12 is not None and dc is not None
    assert d12 > d8 > dc
    # the ideal-observer delays at U = 1 rpm/s are 4.08 s and 5.0 s (ln(1 + thr Sf/U)/Sf, hw/faults.py);
    # residual noise makes the first crossing earlier, never later than ideal + 0.5 s
    ideal = lambda thr: math.log(1 + thr * 0.3 / 1.0) / 0.3  # noqa: E731
    assert d8 < ideal(8) + 0.5 and d12 < ideal(12) + 0.5


@pytest.mark.parametrize("drift", [0.3, -0.3])
def test_resistance_drift_needs_online_identification(drift):
    """+-30 % R over 60 s: RLS keeps zero false alarms, the fixed model does not."""
    # the paper preset with its RLS switched on (no rate limit): R +-30 % in 60 s is
    # 0.5 %/s, faster than the default's rate limit (docs/guide/core.md, "The default is robust")
    with_rls = sim("drift", "paper", r_drift=drift)
    fixed = sim("drift", "paper", r_drift=drift, rls__enabled="false")
    assert with_rls.summary["detections"] == 0
    assert fixed.summary["false_alarms"] > 0
    assert with_rls.summary["rls_R_final"] == pytest.approx(1.01 * (1 + drift), rel=0.03)


def test_intermittent_faults_switch_in_and_out_and_keep_tracking():
    r = sim("intermittent", fdi__policy="robust")
    kinds = [e.kind for e in r.events]
    assert kinds.count("detection") >= 2 and kinds.count("readmission") >= 1
    assert r.summary["false_alarms"] == 0
    assert r.summary["max_speed_error_rpm"] < 10.0


def test_deterministic_for_a_seed_and_sensitive_to_it():
    a = sim("abrupt", duration_s=4)
    b = sim("abrupt", duration_s=4)
    c = sim("abrupt", duration_s=4, seed=7)
    assert a.signals["w_hat"] == b.signals["w_hat"]
    assert a.signals["w_hat"] != c.signals["w_hat"]


def test_coarse_simulator_substep_agrees_with_the_drive_s_50_us():
    """The simulator's 500 us sub-step against the real-time drive's 50 us: the
    estimate and tracking figures agree within 0.3 rpm (noise of a 10 s run)."""
    fine = sim("fault-free", duration_s=10, plant__substep_us=50, command_delay_us=500).summary
    coarse = sim("fault-free", duration_s=10).summary
    for k in ("estimate_rms_rpm", "tracking_rms_rpm"):
        assert coarse[k] == pytest.approx(fine[k], abs=0.3)


@pytest.mark.parametrize("kind", ["itsm", "pi", "smc"])
def test_every_controller_survives_the_abrupt_fault(kind):
    r = sim("abrupt", controller__kind=kind)
    assert r.summary["detected_at_s"] is not None
    assert r.summary["tracking_rms_after_detection_rpm"] < 5.0


def test_sim_cli_writes_signals_and_summary(tmp_path):
    out = tmp_path / "run"
    r = run_cli(["sim", "abrupt", "--set", "fault.at_s=3", "--duration", "5", "--out", str(out)])
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("fault_at_s", "detected_at_s", "detections", "false_alarms", "estimate_rms_rpm", "tracking_rms_rpm",
                "max_speed_error_rpm", "sim_seconds", "wall_seconds"):
        assert key in s
    assert s["fault_at_s"] == 3.0 and s["sim_seconds"] == pytest.approx(5.0)
    header = (out / "signals.csv").read_text().splitlines()[0]
    # the columns, and exactly the per-tick record the core declares
    from smofc.sim.lockstep import SIGNALS

    cols = header.split(",")
    assert set("t w_ref w_meas w_hat w_true residual threshold mode i_ref i V".split()) <= set(cols)
    assert tuple(cols) == SIGNALS
    assert len((out / "signals.csv").read_text().splitlines()) == 2501


@pytest.mark.parametrize(
    "args,needle",
    [
        (["nope"], "scenario: 'nope' is not allowed"),
        (["abrupt", "--set", "fdi.polcy=robust"], "did you mean 'policy'"),
        (["abrupt", "--set", "fault.kind=melt"], "fault.kind: 'melt' is out of range"),
        (["abrupt", "--set", "controller.kind=lqr"], "controller.kind: 'lqr' is out of range (allowed: one of itsm, "
                                                     "pi, smc)"),
        (["abrupt", "--set", "plant.r_scale=-1"], "plant.r_scale: -1.0 is out of range"),
        (["abrupt", "--set", "noequals"], "--set: 'noequals' is not allowed"),
        (["abrupt", "--set", "observer.k2=10"], "observer.k2: 10 is too small"),
        (["abrupt", "--set", "reference.speed_rpm=fast"], "reference.speed_rpm: 'fast' is not allowed"),
        (["abrupt", "--set", "command_delay_us=2500"],
         "command_delay_us: 2500 is out of range (allowed: >= 0 and <= the period, 2000 us)"),
        # an old name is refused naming the new one, in the short form given and the full one
        (["abrupt", "--set", "model.v_max=12"], "model.v_max: renamed (allowed: core.model.max_voltage_v"),
        (["abrupt", "--set", "sensors.speed_window=0.001"],
         "sensors.speed_window: renamed (allowed: drive.sensors.speed_window_s"),
        (["abrupt", "--set", "fault.at=3"], "fault.at: renamed (allowed: fault.at_s"),
        (["abrupt", "--set", "plant.loads=[{kind: step, at: 1, magnitude: 0.01}]"],
         "plant.loads[0].at: renamed (allowed: drive.plant.loads[0].at_s"),
    ],
)
def test_bad_scenario_values_are_one_line_exit_2(tmp_path, args, needle):
    r = run_cli(["sim", *args, "--out", str(tmp_path / "x")])
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_scenario_file_with_a_base(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("base: incipient\nduration_s: 8\nfault: {slope: 0.7}\nplant: {r_scale: 1.2}\n")
    out = tmp_path / "o"
    r = run_cli(["sim", str(f), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["sim_seconds"] == pytest.approx(8.0) and s["fault_kind"] == "incipient"


@pytest.mark.slow
def test_the_simulator_guide_s_lockstep_figures_are_what_a_run_gives_now(tmp_path):
    """scripts/sim_figures.py --check re-runs every lockstep figure docs/guide/simulator.md
    quotes; and it can fail: a page with one figure changed is refused, naming it."""
    script = [sys.executable, str(ROOT / "scripts" / "sim_figures.py"), "--check"]
    r = subprocess.run(script, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    text = (ROOT / "docs" / "guide" / "simulator.md").read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| fault-free 100 rpm |"))
    bad = tmp_path / "simulator.md"
    bad.write_text(text.replace(row, row.replace("tracking RMS 0.", "tracking RMS 9.")))
    r = subprocess.run(script + ["--page", str(bad)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1 and "fault-free 100 rpm" in r.stderr, r.stderr


def test_a_scenario_is_the_drive_s_and_the_daemon_s_own_configs(tmp_path):
    """``drive:`` takes configs/drive.yaml as it is and ``core:`` the daemon's core section:
    the scenario is built from the same dataclasses, and the short keys
    name the same fields as the full ones."""
    import yaml

    from hw.config import DriveConfig
    from smofc_common.config import ConfigError, load
    from smofc_daemon.daemon.config import DaemonConfig

    f = tmp_path / "full.yaml"
    f.write_text(yaml.safe_dump({"drive": yaml.safe_load((ROOT / "configs/drive.yaml").read_text()),
                                 "core": yaml.safe_load((ROOT / "configs/default.yaml").read_text())["core"]}))
    sc = load_scenario(str(f))
    assert sc.drive == load(DriveConfig, ROOT / "configs/drive.yaml")
    assert sc.core == load(DaemonConfig, ROOT / "configs/default.yaml").core
    # what the simulator derives: the seed and a speed window of one period
    dc = sc.drive_config()
    assert dc.sensors.seed == sc.seed and dc.sensors.speed_window_s == sc.core.period_s
    base = load_scenario("incipient")
    for short, full, value in [("plant.r_scale", "drive.plant.scale.r_scale", 1.2),
                               ("sensors.speed_noise_rms_rpm", "drive.sensors.speed_noise_rms_rpm", 2.0),
                               ("fdi.threshold_rpm", "core.fdi.threshold_rpm", 12.0),
                               ("period_s", "core.period_s", 0.001),
                               ("fault.slope", "fault.params.slope", 0.7)]:
        assert set_key(base, short, str(value)) == set_key(base, full, str(value)) != base, short
    # a bad value is named by the key as given, in one line
    with pytest.raises(ConfigError, match=r"^fdi\.threshold_rpm: -1\.0 is out of range"):
        set_key(base, "fdi.threshold_rpm", "-1")
    with pytest.raises(ConfigError, match=r"^fault\.slope: .*out of range"):
        set_key(base, "fault.slope", "-1")
    with pytest.raises(ConfigError, match=r"^fault\.slpoe: unknown key"):
        set_key(base, "fault.slpoe", "1")
