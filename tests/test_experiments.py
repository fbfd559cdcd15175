"""The experiment report's arithmetic (fits, ratios, rates) and a reduced run of the
whole command (3 slopes x 2 seeds, 72 s of fault-free running)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from smofc.experiments import analysis as A
from smofc.experiments.runner import Outcome
from tests.support.common import run_cli

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep


def test_quadratic_fit_recovers_the_papers_coefficients():
    sf = np.linspace(0.3, 1.3, 11)
    dd = -0.506 * sf ** 2 - 2.345 * sf + 4.871
    f = A.fit_quadratic(sf, dd)
    assert f == pytest.approx({"a": -0.506, "b": -2.345, "c": 4.871}, abs=1e-9)
    assert A.eval_fit(f, 0.3) == pytest.approx(4.12, abs=0.005)  # the paper's Dd(0.3)
    # with 0.05 s of noise the fit stays close (least squares over 11 points)
    rng = np.random.default_rng(3)
    g = A.fit_quadratic(sf, dd + rng.normal(0, 0.05, sf.size))
    assert abs(A.eval_fit(g, 0.8) - A.eval_fit(f, 0.8)) < 0.1


def test_table_rows_ratio_and_missing_values():
    r = A.row("e", "q", 4.2, 4.41)
    assert r["ratio"] == pytest.approx(1.05) and set(r) == {"experiment", "quantity", "paper", "ours", "ratio", "note"}
    assert A.row("e", "q", 0, 1)["ratio"] is None  # 'immediately' has no ratio
    assert A.row("e", "q", None, 3.0)["ratio"] is None
    assert A.row("e", "q", 1.0, None)["ratio"] is None


def test_false_alarm_rate_and_its_poisson_bound():
    mk = lambda n, secs: Outcome("x", {"detections": n, "sim_seconds": secs})  # noqa: E731
    out = {"far/paper/0": mk(0, 1800.0), "far/paper/1": mk(0, 1800.0), "far/cusum/0": mk(1, 1800.0),
           "far/cusum/1": mk(2, 1800.0)}
    r = A.far_per_hour(out, ("paper", "cusum"))
    assert r["paper"]["per_hour"] == 0.0 and r["paper"]["hours"] == pytest.approx(1.0)
    assert r["paper"]["upper95_per_hour"] == pytest.approx(-math.log(0.05))  # 3.0 per hour for none seen
    assert r["cusum"]["per_hour"] == pytest.approx(3.0)
    assert r["cusum"]["upper95_per_hour"] == pytest.approx(7.754, abs=0.01)  # Poisson table, k = 3


def test_delay_rows_count_a_missed_detection_as_its_whole_window():
    mk = lambda d: Outcome("x", {"detection_delay_s": d, "sim_seconds": 15.0, "fault_at_s": 5.0})  # noqa: E731
    out = {"sweep/paper/0.3/1": mk(4.0), "sweep/paper/0.3/2": mk(None)}
    (row,) = A.delay_rows(out, ("paper",), (0.3,), (1, 2))
    assert row["mean_s"] == pytest.approx(7.0) and row["missed"] == 1 and row["n"] == 2


def test_bursts_are_rising_edges_of_the_sensor_error():
    sig = {"w_meas": [0, 30, 30, 0, 0, 30, 0], "w_true": [0] * 7}
    assert A.bursts(sig) == 2


@pytest.mark.slow
def test_the_reduced_experiment_writes_report_figures_and_results(tmp_path):
    out = tmp_path / "exp"
    r = run_cli(["experiment", "paper", "--out", str(out), "--quick"], timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((out / "results.json").read_text())
    for row in res["paper_table"]:
        assert {"experiment", "quantity", "paper", "ours", "ratio"} <= set(row)
    assert {(x["slope"], x["detector"]) for x in res["delay_vs_slope"]} == {
        (s, d) for s in (0.3, 0.8, 1.3) for d in ("paper", "cusum")}
    assert all(x["n"] == 2 for x in res["delay_vs_slope"])
    assert set(res["fit"]["paper"]) == {"a", "b", "c"} and set(res["fit"]["cusum"]) == {"a", "b", "c"}
    assert set(res["false_alarm_rate_per_hour"]) == {"paper", "cusum"}
    # what the report claims of the full run holds for the reduced one: no false alarm in
    # the fault-free runs with either detector, and CUSUM earlier than the threshold at
    # every slope (the full run: 3.22 s against 4.19 s at Sf 0.3)
    assert res["false_alarm_rate_per_hour"] == {"paper": 0.0, "cusum": 0.0}, res["false_alarms"]
    dd = {(x["slope"], x["detector"]): x["mean_s"] for x in res["delay_vs_slope"]}
    for slope in (0.3, 0.8, 1.3):
        assert dd[(slope, "cusum")] < dd[(slope, "paper")], dd
    # the criteria that hold even for the reduced run
    assert res["experiments"]["abrupt"]["detection_delay_samples"] <= 2
    assert abs(res["calibration"]["mean_dd_s"] - 4.2) <= 0.15 * 4.2  # U calibrated once, within 15 %
    report = (out / "report.md").read_text()
    assert report.index("| experiment | quantity | paper | ours |") < report.index("## 1. Abrupt")
    for png in ("fig1_abrupt.png", "fig2_incipient.png", "fig3_resistance.png", "fig4_intermittent.png",
                "fig5_reversal.png", "fig6_controllers.png", "fig7_delay_vs_slope.png", "fig8_drift.png"):
        assert (out / png).stat().st_size > 20000 and f"]({png})" in report
    assert "What we do better than the paper" in report


def test_experiment_cli_errors_are_one_line():
    r = run_cli(["experiment", "paper", "--out", "/tmp/x", "--workers", "0"])
    assert r.returncode == 2 and "--workers: 0 is out of range" in r.stderr
    r = run_cli(["experiment", "everything", "--out", "/tmp/x"])
    assert r.returncode == 2 and r.stderr.count("\n") == 1


@pytest.mark.slow
def test_robustness_experiment_quick(tmp_path):
    """`smofc experiment robustness --quick`: the report, three figures and the JSON; the
    default has no false alarm on its reduced grid where the paper preset has some, and
    the false-alarm bound is the Poisson one (0 in T hours: -ln(0.05)/T = 3.0/T)."""
    import json as _json

    from smofc.sweep.stats import poisson_upper

    out = tmp_path / "rob"
    r = run_cli(["experiment", "robustness", "--quick", "--out", str(out)], timeout=600)
    assert r.returncode == 0, r.stderr
    res = _json.loads((out / "robustness.json").read_text())
    t = res["totals"]
    assert t["default"]["false_alarms"] == 0 and t["paper"]["false_alarms"] > 0
    assert t["default"]["abrupt_within_2_samples"] == t["default"]["cells"]
    assert t["default"]["per_hour_upper95"] == pytest.approx(-math.log(0.05) / t["default"]["hours"], rel=1e-6)
    assert poisson_upper(2, 1.0) == pytest.approx(6.2958, rel=1e-3)  # chi2(0.95, 6) / 2
    for f in ("fig_robustness_false_alarms.png", "fig_robustness_incipient.png", "fig_tradeoff.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "robustness.md").read_text()
    assert "| default | 0 |" in md and "CUSUM on the low-passed residual (the default)" in md
    # the trade-off at zero false alarms: each detector's fastest setting without one, and
    # ours against the paper's detector, computed from the curves (not written by hand)
    z = res["at_zero_false_alarms"]
    ours, theirs = z["best"]["CUSUM on the low-passed residual (the default)"], \
        z["best"]["threshold on the raw residual (the paper's detector)"]
    assert ours is not None and theirs is not None
    assert z["ratio_ours_to_threshold"] == pytest.approx(
        ours["incipient_delay_mean_s"] / theirs["incipient_delay_mean_s"])
    assert f"**{z['ratio_ours_to_threshold']:.2f}x**" in md


def test_the_poisson_bound_holds_for_many_alarms():
    """Above ~745 expected events exp(-mu) underflows; the bound must stay above the rate
    (normal approximation: n + 1.645 sqrt(n))."""
    from smofc.sweep.stats import poisson_upper

    n, hours = 3299, 1.2
    assert poisson_upper(n, hours) == pytest.approx((n + 1.645 * math.sqrt(n) + 1) / hours, rel=0.01)


def test_the_paper_preset_reproduces_the_committed_report():
    """The default changed; the reproduction runs the paper preset and must give
    the committed docs/paper-report/results.json figures exactly (lockstep is
    deterministic): four experiments re-run at the committed U."""
    from smofc.experiments import catalog as C
    from smofc.experiments.runner import run_job
    from tests.support.common import ROOT

    committed = json.loads((ROOT / "docs/paper-report/results.json").read_text())
    u = committed["calibration"]["u_rpm_s"]
    jobs = {j.key: j for j in C.experiment_jobs(u)}
    for key, fields in (("incipient_thr12", ("detection_delay_s", "detections")),
                        ("r120_rls", ("detection_delay_s", "detections", "rls_R_final")),
                        ("drift_rls", ("detections", "rls_R_final")), ("reversal", ("detections", "tracking_rms_rpm"))):
        assert jobs[key].preset == "paper"
        s = run_job(jobs[key]).summary
        for f in fields:
            assert s[f] == pytest.approx(committed["experiments"][key][f], rel=1e-9), (key, f)
