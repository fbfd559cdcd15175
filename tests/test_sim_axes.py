"""`axes:` in the lockstep simulator and the sweep: independent plants, each axis the run of
its own scenario (the same core and plant code, N times), as the daemon's axes: say it."""

from __future__ import annotations

import dataclasses
import json

import pytest
import yaml

from smofc.sim.lockstep import TIMING_KEYS, simulate
from smofc.sim.scenario import load_scenario
from smofc.sweep.study import load_study
from smofc_common.config import ConfigError
from tests.support.common import assert_one_line_error, run_cli

pytestmark = pytest.mark.lockstep

AXES = {"base": "fault-free", "duration_s": 12.0,
        "axes": [{"node": 1}, {"node": 2, "fault": {"kind": "abrupt", "at_s": 8.0}},
                 {"node": 5, "core": {"reference": {"speed_rpm": 200.0}}}]}


def _file(tmp_path, data, name="axes.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return str(p)


def _metrics(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def test_each_axis_is_the_run_of_its_own_single_axis_scenario(tmp_path):
    sc = load_scenario(_file(tmp_path, AXES))
    axes = dict(sc.axis_scenarios())
    assert sorted(axes) == [1, 2, 5]
    plain = load_scenario("fault-free")
    plain = dataclasses.replace(plain, duration_s=12.0)
    # node 1: the scenario itself; node 2: with its own fault and the seed + 1000
    assert _metrics(simulate(axes[1]).summary) == _metrics(simulate(plain).summary)
    two = dataclasses.replace(plain, seed=plain.seed + 1000, fault=axes[2].fault)
    assert _metrics(simulate(axes[2]).summary) == _metrics(simulate(two).summary)
    assert axes[2].fault.kind == "abrupt" and axes[1].fault.kind == "none"
    assert axes[5].core.reference.speed_rpm == 200.0 and axes[5].core.model == axes[1].core.model


def test_smofc_sim_writes_a_run_per_axis_and_one_object(tmp_path):
    out = tmp_path / "o"
    r = run_cli(["sim", _file(tmp_path, AXES), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    got = {a["node"]: a for a in json.loads(r.stdout)["axes"]}
    assert sorted(got) == [1, 2, 5]
    assert got[2]["detections"] == 1 and got[1]["detections"] == got[5]["detections"] == 0
    for n in (1, 2, 5):
        s = json.loads((out / f"axis{n}" / "summary.json").read_text())
        assert s["detections"] == got[n]["detections"] and (out / f"axis{n}" / "signals.csv").exists()


def test_a_sweep_of_a_multi_axis_base_runs_each_axis_at_each_point(tmp_path):
    study = {"base": _file(tmp_path, AXES), "duration_s": 6.0, "axes": {"fdi.threshold_rpm": [6, 10]}, "seeds": 2}
    st = load_study(_file(tmp_path, study, "study.yaml"))
    assert len(st.runs) == 2 * 3 * 2
    pts = {(dict(r.point)["fdi.threshold_rpm"], dict(r.point)["node"]) for r in st.runs}
    assert pts == {(t, n) for t in (6, 10) for n in (1, 2, 5)}
    for r in st.runs:
        node = dict(r.point)["node"]
        assert r.scenario.seed == r.seed + 1000 * (node - 1) and not r.scenario.axes
        assert r.scenario.core.fdi.threshold_rpm == dict(r.point)["fdi.threshold_rpm"]
        assert (r.scenario.fault.kind == "abrupt") == (node == 2)


def test_a_bad_axis_is_refused_in_one_line_naming_the_key(tmp_path):
    bad = {**AXES, "axes": [{"node": 1}, {"node": 2, "core": {"fdi": {"threshold": 3}}}]}
    with pytest.raises(ConfigError, match=r"axes\[1\]\.core\.fdi\.threshold: "):
        load_scenario(_file(tmp_path, bad)).axis_scenarios()
    r = run_cli(["sim", _file(tmp_path, {**AXES, "axes": [{"node": 2}, {"node": 2}]}, "dup.yaml")])
    assert_one_line_error(r, "axes[1].node: 2 is not allowed (allowed: a node no other axis has)")


def test_the_recording_has_each_axis_under_its_node_and_a_tab_each(tmp_path):
    from smofc_daemon.telemetry.rerun_sink import blueprint
    from tests.support.rrd import read_rrd

    bp = blueprint((1, 2, 5)).root_container
    assert type(bp).__name__ == "Tabs" and [c.name for c in bp.contents] == ["axis 1", "axis 2", "axis 5"]
    assert bp.contents[1].contents[0].origin == "/axis2/speed"
    one = blueprint((1,)).root_container  # one axis: the paths it always had
    assert type(one).__name__ == "Vertical" and one.contents[0].origin == "/speed"
    rrd = tmp_path / "axes.rrd"
    r = run_cli(["sim", _file(tmp_path, {**AXES, "duration_s": 4.0}), "--out", str(tmp_path / "o"),
                 "--rerun", f"save={rrd}"])
    assert r.returncode == 0, r.stderr
    rows, _t = read_rrd(rrd)
    n = round(4.0 / 0.002)
    assert all(rows[f"/axis{k}/speed/measured"] == n and rows[f"/axis{k}/speed/true"] == n for k in (1, 2, 5))
    assert "/speed/measured" not in rows
