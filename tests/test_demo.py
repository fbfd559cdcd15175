"""`scripts/demo.sh`, the README's first command, as a new user runs it: the shipped
defaults (configs/demo.yaml) on the local bus, an incipient fault (Sf 0.3 1/s, U 1 rpm/s)
injected at ~6 s, the report it prints. Its promises are the demo table of docs/performance.md: no
SAFE_STOP, no false detection, one switch to the estimate, detected faster than the
paper, the true speed held once on the estimate.

The defaults ride through up to 9 missing samples (18 ms) on the last command, the
stretched ticks this VM gives a busy process several times a minute
(scripts/bench/stretch.py); 10 in a row stop the motor, and the demo does not restart it:
that stop is the promised reaction, not a defect. A run that stopped is therefore run
again (at most ``RUNS`` in all) only when its one cause was samples missing, as its log
says; any other stop fails at once."""

from __future__ import annotations

import json
import re

from tests.support.common import wait_for

#: the paper's detection delay for this fault (Sec. IV: Sf 0.3 at its 8 rpm threshold),
#: which the default must beat
PAPER_DELAY_S = 4.2
#: the README's target for the true-speed error once the feedback is on the estimate, rpm
PEAK_AFTER_DETECTION_RPM = 10.0
#: runs of the demo before a machine whose stalls stop every one is reported
RUNS = 3


def _demo(procs, out, monkeypatch) -> tuple[dict, str, list[str]]:
    monkeypatch.setenv("OUT", str(out))  # the demo's own bus directory is the test's (bus_env)
    p = procs.start(["bash", "scripts/demo.sh"], name=f"demo-{out.name}")
    assert wait_for(lambda: p.poll() is not None, 240.0, 0.5), "the demo did not finish"
    text = open(p.log_path).read()
    # the SAFE_STOPs but the one of the demo's own end (SIGTERM: shutdown)
    stops = [r for r in re.findall(r"SAFE_STOP: (\w+)", (out / "daemon.log").read_text()) if r != "shutdown"]
    # a stopped run detects nothing and the demo says so with exit 1
    assert p.returncode == 0 or stops, text[-3000:]
    return json.loads((out / "report.json").read_text()), text, stops


def test_the_demo_detects_the_incipient_fault_once_and_holds_the_speed(bus_env, procs, tmp_path, monkeypatch):
    stopped = []
    for run in range(RUNS):
        rep, text, stops = _demo(procs, tmp_path / f"demo{run}", monkeypatch)
        assert rep["safe_stops"] == len(stops), (rep, stops)
        if not stops:
            break
        # the one stop a stall of this machine may cause; anything else is a defect
        assert set(stops) == {"samples_missing"}, (stops, text[-3000:])
        stopped.append(stops)
    else:
        raise AssertionError(f"every one of {RUNS} demo runs stopped on samples missing: {stopped}")
    assert rep["false_detections"] == 0 and rep["switches"] == 1, rep
    assert rep["delay_s"] is not None and 0.0 < rep["delay_s"] < PAPER_DELAY_S, rep
    assert rep["error_peak_after_detection_rpm"] <= PEAK_AFTER_DETECTION_RPM, rep
    out = tmp_path / f"demo{run}"
    assert (out / "run.log").stat().st_size > 0 and (out / "demo.rrd").stat().st_size > 0
    assert "SAFE_STOPs" in text and "detection" in text.lower()  # the report a user reads
