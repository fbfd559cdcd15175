"""``smofc sweep``: studies on Dask, their table, resume, a lost worker, bad input.

The sweeps here run the real command (``python -m smofc.cli sweep``) on a real Dask
LocalCluster, or on a scheduler and workers this test starts with Dask's own ``dask
scheduler`` / ``dask worker`` commands; every process is stopped by its pid."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from smofc.sim.lockstep import SUMMARY_KEYS, TIMING_KEYS
from smofc.sweep import stats
from smofc.sweep.store import STORE, Store
from smofc.sweep.study import load_study, parse
from tests.support.common import ROOT, SMOFC, _alive, assert_one_line_error, run_cli, wait_for

#: computation only, but not marked lockstep: a study runs on every CPU itself (two Dask
#: workers), and beside the other computation-only tests on both CPUs the part took 285 s
#: against 173 s without it (the sweep tests alone, one at a time: ~85 s)
pytestmark = pytest.mark.dask

#: columns that measure the machine, not the run: two runs of the same parameters differ in them
MACHINE = set(TIMING_KEYS) | {"run_seconds"}

DASK = str(Path(sys.executable).with_name("dask"))


def study_file(tmp_path: Path, data: dict, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def table(out: Path) -> dict[str, list]:
    return pq.read_table(out / "results.parquet").to_pydict()


def store_lines(out: Path) -> list[dict]:
    p = out / STORE
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []


def same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (the LocalCluster's worker processes)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def assert_gone(pids: set[int]) -> None:
    """The command's own processes (LocalCluster workers, multiprocessing's resource
    tracker) end by themselves once it has exited: the tracker on its pipe's EOF, a worker
    on its nanny's terminate, which can take a moment on a busy machine (as conftest's
    Procs.stop_all allows 10 s). One still there after that is left running: killed, and
    the test fails naming it."""
    if wait_for(lambda: not [q for q in pids if _alive(q)], 10.0, 0.02):
        return
    left = {}
    for q in pids:
        if _alive(q):
            try:
                left[q] = Path(f"/proc/{q}/cmdline").read_text().replace("\0", " ")[:100]
                os.kill(q, signal.SIGKILL)
            except OSError:
                pass
    assert not left, f"processes left running: {left}"


def start_sweep(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(SMOFC + ["sweep", *args], stdout=subprocess.PIPE, stderr=open(log, "w"), text=True,
                            cwd=ROOT, env=os.environ.copy())


def stop(p: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 20.0) -> None:
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- the study file ------------------------------------------------------------------------
def test_a_study_expands_to_one_run_per_point_and_seed():
    st = parse({"base": "incipient", "duration_s": 4, "set": {"fdi.detector": "threshold"},
                "axes": {"fdi.threshold_rpm": [6, 8], "fault.slope": {"from": 0.3, "to": 1.3, "steps": 5},
                         "plant.r_scale": {"from": 0.8, "to": 1.25, "steps": 3, "scale": "log"}},
                "seeds": [3, 5]})
    assert len(st.runs) == 2 * 5 * 3 * 2
    assert st.axes[1].values == (0.3, 0.55, 0.8, 1.05, 1.3)  # both ends, no binary noise (0.55, not 0.5499..)
    assert st.axes[2].values == pytest.approx((0.8, 1.0, 1.25))  # geometric: 0.8 * (1.25/0.8)^(k/2)
    first, last = st.runs[0], st.runs[-1]
    assert first.point == (("fdi.threshold_rpm", 6), ("fault.slope", 0.3), ("plant.r_scale", 0.8)) and first.seed == 3
    assert last.point == (("fdi.threshold_rpm", 8), ("fault.slope", 1.3), ("plant.r_scale", 1.25)) and last.seed == 5
    # every key reached the scenario the simulator runs
    sc = last.scenario
    assert (sc.core.fdi.threshold_rpm, sc.fault.params["slope"], sc.drive.plant.scale.r_scale, sc.seed, sc.duration_s,
            sc.core.fdi.detector) == (8, 1.3, pytest.approx(1.25), 5, 4.0, "threshold")
    # a run's hash is its full parameters: unique, the same when read again, another for any change
    assert len({r.digest for r in st.runs}) == len(st.runs)
    again = parse({"base": "incipient", "duration_s": 4, "set": {"fdi.detector": "threshold"},
                   "axes": {"fdi.threshold_rpm": [6, 8], "fault.slope": {"from": 0.3, "to": 1.3, "steps": 5},
                            "plant.r_scale": {"from": 0.8, "to": 1.25, "steps": 3, "scale": "log"}},
                   "seeds": [3, 5]})
    assert [r.digest for r in again.runs] == [r.digest for r in st.runs]
    other = parse({"base": "incipient", "duration_s": 4.002, "set": {"fdi.detector": "threshold"},
                   "axes": {"fdi.threshold_rpm": [6, 8], "fault.slope": {"from": 0.3, "to": 1.3, "steps": 5},
                            "plant.r_scale": {"from": 0.8, "to": 1.25, "steps": 3, "scale": "log"}},
                   "seeds": [3, 5]})
    assert not {r.digest for r in other.runs} & {r.digest for r in st.runs}
    assert parse({"base": "abrupt", "seeds": 3}).seeds == (0, 1, 2)  # N seeds: 0..N-1, as the issue says


def test_the_example_studies_are_valid():
    files = sorted((ROOT / "configs" / "studies").glob("*.yaml"))
    assert len(files) >= 2
    keys = {frozenset(a.key for a in load_study(str(f)).axes) for f in files}
    # the two the issue asks for: delay over threshold x slope, false alarms over threshold x current noise
    assert frozenset({"fdi.threshold_rpm", "fault.slope"}) in keys
    assert frozenset({"fdi.threshold_rpm", "sensors.current_noise_rms_a"}) in keys


BAD = [
    ({"base": "incipient", "axis": {}}, "axis: unknown key"),
    ({"axes": {"fdi.threshold_rpm": [6]}}, "base: missing"),
    ({"base": "incipent"}, "base: scenario: 'incipent' is not allowed"),
    ({"base": "incipient", "axes": {"fdi.treshold_rpm": [6, 8]}}, "axes.fdi.treshold_rpm: unknown key"),
    ({"base": "incipient", "axes": {"fdi.threshold_rpm": [6, -1]}}, "axes.fdi.threshold_rpm: -1"),
    ({"base": "incipient", "axes": {"fault.slope": {"from": 0.3, "to": 1.3}}}, "axes.fault.slope.steps: missing"),
    ({"base": "incipient", "axes": {"fault.slope": {"from": 0.3, "to": 1.3, "steps": 0}}}, "axes.fault.slope.steps: 0"),
    ({"base": "incipient", "axes": {"fault.slope": {"from": 0.3, "to": 1.3, "step": 5}}}, "axes.fault.slope.step: "
                                                                                          "unknown key"),
    ({"base": "incipient", "axes": {"fault.slope": []}}, "axes.fault.slope: []"),
    ({"base": "incipient", "axes": {"fault.slope": [0.3, "x"]}}, "axes.fault.slope:"),
    ({"base": "incipient", "axes": {"seed": [1, 2]}}, "axes.seed: not allowed"),
    ({"base": "incipient", "set": {"fdi.policy": "sometimes"}}, "set.fdi.policy: 'sometimes'"),
    ({"base": "incipient", "duration_s": -3}, "duration_s: -3"),
    # an old key is refused naming the new one
    ({"base": "incipient", "duration": 20}, "duration: renamed (allowed: duration_s"),
    ({"base": "incipient", "set": {"fault.at": 3}}, "set.fault.at: renamed (allowed: fault.at_s"),
    ({"base": "incipient", "seeds": 0}, "seeds: 0"),
    ({"base": "incipient", "seeds": [1, -2]}, "seeds: [1, -2]"),
    ({"base": "incipient", "preset": "fast"}, "preset: 'fast'"),
    ({"base": "incipient", "metrics": ["speed"]}, "metrics: 'speed'"),
    # gains that fail the observer's start-up check are refused as smofc sim refuses them
    ({"base": "incipient", "axes": {"observer.k2": [80, 1]}}, "axes: at observer.k2=1: "),
]


@pytest.mark.parametrize("data,needle", BAD, ids=[n for _, n in BAD])
def test_a_bad_study_file_is_one_line_naming_the_key_exit_2(tmp_path, data, needle):
    f = study_file(tmp_path, data)
    out = tmp_path / "out"
    r = run_cli(["sweep", str(f), "--out", str(out), "--serial"])
    assert_one_line_error(r, needle)
    assert str(f) in r.stderr and not out.exists()  # nothing started, nothing written


def test_a_study_that_is_not_yaml_or_missing_is_one_line(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("base: incipient\naxes: {fdi.threshold_rpm: [6, 8\n")
    assert_one_line_error(run_cli(["sweep", str(f), "--out", str(tmp_path / "o"), "--serial"]), "invalid YAML")
    assert_one_line_error(run_cli(["sweep", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]), "not found")


# -- statistics ------------------------------------------------------------------------------
def test_t_quantiles_and_intervals_are_the_textbook_ones():
    # Student's t 0.975 (any table): df 1 12.706, 10 2.228, 30 2.042, 40 2.021, 60 2.000, 120 1.980
    for df, t in ((1, 12.706), (10, 2.228), (30, 2.042), (40, 2.021), (60, 2.000), (120, 1.980)):
        assert stats.t975(df) == pytest.approx(t, abs=6e-4), df
    s = stats.mean_ci([1.0, 2.0, 3.0, 4.0])
    h = 3.1824 * math.sqrt(5 / 3) / 2  # t(3) sd / sqrt(n)
    assert s["mean"] == 2.5 and s["ci95"] == pytest.approx([2.5 - h, 2.5 + h])
    lo, hi = stats.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)  # Wilson 0/10: [0, 0.278]
    lo, hi = stats.wilson(10, 10)
    assert hi == pytest.approx(1.0, abs=1e-12) and lo == pytest.approx(0.7225, abs=1e-4)


def test_the_store_keeps_finished_runs_and_skips_a_cut_line(tmp_path):
    st = parse({"base": "fault-free", "duration_s": 0.5, "seeds": 3})
    s = Store(tmp_path)
    s.add(st.runs[0], {"digest": st.runs[0].digest, "summary": {}, "events": "[]", "run_seconds": 0.1, "code": "x"})
    s.close()
    with open(tmp_path / STORE, "a") as f:  # a study killed while writing its second line
        f.write('{"digest": "' + st.runs[1].digest + '", "summ')
    s = Store(tmp_path)
    assert st.runs[0].digest in s and st.runs[1].digest not in s and s.cut == 1
    s.add(st.runs[1], {"digest": st.runs[1].digest, "summary": {}, "events": "[]", "run_seconds": 0.1, "code": "x"})
    s.close()
    s = Store(tmp_path)
    assert st.runs[1].digest in s and s.lines == 2 and s.cut == 1  # the new line did not join the cut one


def test_a_stop_that_comes_while_a_run_is_filed_waits_until_it_is_filed(tmp_path):
    """SIGTERM between the line's fsync and the store's memory once left a run in
    runs.jsonl that the interrupted table lacked: the stop now waits for the filing."""
    from smofc.sweep import sweep_cli

    st = parse({"base": "fault-free", "duration_s": 0.5, "seeds": 1})
    s = Store(tmp_path)
    with pytest.raises(sweep_cli._Stop, match="SIGTERM"):
        with sweep_cli._filing_run():
            sweep_cli._on_stop(signal.SIGTERM, None)  # the signal arrives mid-filing
            s.add(st.runs[0], {"digest": st.runs[0].digest, "summary": {}, "events": "[]", "run_seconds": 0.1,
                               "code": "x"})
    s.close()
    assert st.runs[0].digest in s and Store(tmp_path).lines == 1  # filed, in memory and on disk
    with pytest.raises(sweep_cli._Stop):  # outside a filing a stop is at once
        sweep_cli._on_stop(signal.SIGTERM, None)


# -- the sweep on Dask -------------------------------------------------------------------------
#: 2 x 2 points x 3 seeds; runs of 12 s and 4 s alternate, so that on two workers they
#: finish out of the order they were sent in (a table put together in the order runs
#: arrive, or a result filed under another run, shows)
SMALL = {"base": "incipient", "set": {"fdi.detector": "threshold", "fault.at_s": 1, "fault.slope": 1.3},
         "axes": {"fdi.threshold_rpm": [6, 12], "duration_s": [12, 4]}, "seeds": 3}


def test_a_sweep_on_two_workers_gives_exactly_the_serial_table(tmp_path):
    f = study_file(tmp_path, SMALL)
    r = run_cli(["sweep", str(f), "--out", str(tmp_path / "serial"), "--serial"], timeout=120)
    assert r.returncode == 0, r.stderr
    log = tmp_path / "cluster.log"
    p = start_sweep([str(f), "--out", str(tmp_path / "cluster"), "--workers", "2"], log)
    workers = set()
    while p.poll() is None:  # the LocalCluster's processes, to check they are gone afterwards
        workers |= children(p.pid)
        time.sleep(0.05)
    stdout = p.stdout.read()
    assert p.returncode == 0, log.read_text()
    info = json.loads(stdout)
    assert info["engine"] == "dask-local" and info["workers"] == 2 and info["ran"] == 12
    assert workers
    assert_gone(workers)

    a, b = table(tmp_path / "serial"), table(tmp_path / "cluster")
    # one row per run; a column per axis named by its key, seed, every summary key, run time
    cols = ["fdi.threshold_rpm", "duration_s", "seed", *SUMMARY_KEYS, "events", "run_seconds", "run_hash"]
    assert list(a) == cols and list(b) == cols and len(a["seed"]) == 12
    assert a["fdi.threshold_rpm"] == [6] * 6 + [12] * 6 and a["duration_s"] == [12] * 3 + [4] * 3 + [12] * 3 + [4] * 3
    assert a["seed"] == [0, 1, 2] * 4 and a["sim_seconds"] == pytest.approx([12] * 3 + [4] * 3 + [12] * 3 + [4] * 3)
    for c in cols:
        if c not in MACHINE:
            assert all(same(x, y) for x, y in zip(a[c], b[c])), c
    # the runs did differ (a table of constants would compare equal trivially): a higher
    # threshold detects later, and the seeds give different noise
    d = a["detection_delay_s"]
    assert all(x is not None for x in d) and min(d[6:]) > max(d[:6]) and d[0] != d[1]
    # the cluster really spread the runs over two processes, neither of them this one
    procs = {row["worker"] for row in store_lines(tmp_path / "cluster")}
    assert len(procs) == 2, procs
    # the summary has each point's mean with its interval, and the figures exist
    summ = json.loads((tmp_path / "cluster" / "summary.json").read_text())
    pt = summ["points"][0]
    assert summ["complete"] and pt["point"] == {"fdi.threshold_rpm": 6, "duration_s": 12} and pt["runs"] == 3
    m = pt["metrics"]["detection_delay_s"]
    assert m["mean"] == pytest.approx(sum(d[:3]) / 3) and m["ci95"][0] < m["mean"] < m["ci95"][1]
    for name in ("detection_delay_s", "false_alarms", "estimate_rms_rpm", "tracking_rms_rpm"):
        assert (tmp_path / "cluster" / f"fig_{name}.png").stat().st_size > 10_000


LONG = {"base": "incipient", "duration_s": 30, "set": {"fault.at_s": 3},
        "axes": {"fault.slope": {"from": 0.5, "to": 1.3, "steps": 8}}, "seeds": 2}


#: the killed-worker study: long enough that runs remain for the survivor after the second
#: worker's first run. With LONG's 16 a CI run had w2 start so late, beside the guest, that
#: w1 had done 15 when w2 had done one: the one run left was the one in flight, and what
#: the survivor took after it could not be judged
KILLED = {**LONG, "seeds": 4}
KILLED_RUNS = 8 * 4


def test_an_interrupted_sweep_resumes_with_only_the_missing_runs(tmp_path):
    f = study_file(tmp_path, LONG)
    out = tmp_path / "out"
    log = tmp_path / "first.log"
    p = start_sweep([str(f), "--out", str(out), "--workers", "2"], log)
    try:
        assert wait_for(lambda: len(store_lines(out)) >= 3 or p.poll() is not None, 90, 0.02)
        kids = children(p.pid)
        p.send_signal(signal.SIGTERM)
        p.wait(30)
    finally:
        stop(p)
    first = store_lines(out)
    assert p.returncode == 1 and "--resume" in log.read_text(), log.read_text()
    assert 3 <= len(first) < 16, "the interruption came too late to test anything"
    assert_gone(kids)
    assert len(table(out)["seed"]) == len(first)  # the table has what was done

    # without --resume the directory's runs are not overwritten
    r = run_cli(["sweep", str(f), "--out", str(out)])
    assert_one_line_error(r, "--resume")
    assert store_lines(out) == first

    r = run_cli(["sweep", str(f), "--out", str(out), "--workers", "2", "--resume"], timeout=180)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert (info["ran"], info["skipped"]) == (16 - len(first), len(first))
    lines = store_lines(out)
    assert len(lines) == 16 and len({x["digest"] for x in lines}) == 16  # none done twice
    assert lines[: len(first)] == first  # the first runs were kept as they were
    t = table(out)
    assert len(t["seed"]) == 16 and set(t["run_hash"]) == {x["digest"] for x in lines}

    # extended by a seed: only the new seed's runs are done
    f2 = study_file(tmp_path, {**LONG, "seeds": 3}, "more.yaml")
    r = run_cli(["sweep", str(f2), "--out", str(out), "--workers", "2", "--resume"], timeout=180)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert (info["ran"], info["skipped"]) == (8, 16)
    t = table(out)
    assert t["seed"] == [0, 1, 2] * 8
    assert (out / "fig_detection_delay_s.png").exists()  # a one-axis study's figure


def test_a_killed_worker_loses_no_run_and_doubles_none(tmp_path):
    """A cluster started with Dask's own commands: a scheduler and, once the study waits
    on it, two workers. One worker is killed (SIGKILL) in the middle of the study; Dask
    gives its runs to the other."""
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    started: list[subprocess.Popen] = []

    def start(args, name):
        p = subprocess.Popen([DASK, *args], stdout=open(tmp_path / f"{name}.log", "w"), stderr=subprocess.STDOUT,
                             cwd=ROOT, env=os.environ.copy())
        started.append(p)
        return p

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], "scheduler")
        assert wait_for(lambda: _listening(port), 30, 0.1), (tmp_path / "scheduler.log").read_text()
        f = study_file(tmp_path, KILLED)
        out = tmp_path / "out"
        # submitted before any worker exists: the command says so and waits
        sweep = start_sweep([str(f), "--out", str(out), "--scheduler", addr], tmp_path / "sweep.log")
        started.append(sweep)
        assert wait_for(lambda: "has no workers yet" in (tmp_path / "sweep.log").read_text(), 30, 0.1), \
            (tmp_path / "sweep.log").read_text()
        assert sweep.poll() is None and not store_lines(out)
        w1 = start(["worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], "w1")
        w2 = start(["worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], "w2")
        # both workers have done a run (so each is in the study), then one dies mid-run
        assert wait_for(lambda: {x["worker"].rsplit(":", 1)[1] for x in store_lines(out)} >= {str(w1.pid), str(w2.pid)}
                        or sweep.poll() is not None, 120, 0.02), (tmp_path / "sweep.log").read_text()
        before = len(store_lines(out))
        w2.kill()
        w2.wait(10)
        sweep.wait(180)
        assert sweep.returncode == 0, (tmp_path / "sweep.log").read_text()
        assert before < KILLED_RUNS - 1, "the study ended before the worker was killed"
        lines = store_lines(out)
        assert len(lines) == KILLED_RUNS and len({x["digest"] for x in lines}) == KILLED_RUNS
        assert {x["worker"].rsplit(":", 1)[1] for x in lines[before + 1:]} == {str(w1.pid)}  # the rest on the survivor
        t = table(out)
        assert len(t["seed"]) == KILLED_RUNS and all(x is not None for x in t["detection_delay_s"])
        info = json.loads(sweep.stdout.read())
        assert info["engine"] == "dask" and info["ran"] == KILLED_RUNS
    finally:
        for p in reversed(started):
            stop(p)


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_a_scheduler_that_does_not_answer_is_one_line_exit_2(tmp_path):
    f = study_file(tmp_path, SMALL)
    out = tmp_path / "out"
    port = free_port()  # nothing listens there
    t0 = time.monotonic()
    r = run_cli(
        ["sweep", str(f), "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2"],
        timeout=60,
    )
    assert_one_line_error(r, f"--scheduler: tcp://127.0.0.1:{port} does not answer within 2 s")
    assert time.monotonic() - t0 < 30 and not out.exists()
    assert_one_line_error(
        run_cli(["sweep", str(f), "--out", str(out), "--scheduler", "nonsense"]), "--scheduler: 'nonsense'"
    )
    assert_one_line_error(run_cli(["sweep", str(f), "--out", str(out), "--scheduler", f"tcp://127.0.0.1:{port}",
                                   "--workers", "2"]), "--scheduler")
    assert_one_line_error(run_cli(["sweep", str(f), "--out", str(out), "--workers", "0"]), "--workers: 0")
    # the experiments go through the same engine
    assert_one_line_error(run_cli(["experiment", "paper", "--quick", "--out", str(out),
                                   "--scheduler", f"tcp://127.0.0.1:{port}"], timeout=60), "does not answer")
