"""Run a scenario in lockstep: hw's plant and sensors, then the control core, per sample.

The same code as the real-time stack on both sides of the bus: hw.drive_io.DriveIO
(plant, encoder, current ADC, fault stage) and smofc_daemon.core.ControlCore; only the
bus and the clock are left out. The command reaches the plant ``command_delay_us``
after the sample, as it does over the bus. Deterministic for a seed.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path


from hw.drive_io import DriveIO
from smofc_daemon.core.core import RECORD, ControlCore, CoreOutput
from smofc_daemon.core.fdi import MODE_NAMES
from smofc.sim import steps, summary
from smofc.sim.summary import SUMMARY_KEYS  # noqa: F401  (the summary's columns, named here for the studies)
from smofc.sim.scenario import Scenario

#: the columns of a run: sample time, the control core's per-tick record (rpm, A, V) and
#: the plant's true speed (rpm)
SIGNALS = ("t", *RECORD, "w_true")

#: the record's fields of type int (the feedback mode)
_INT_RECORD = tuple(f.name for f in fields(CoreOutput) if f.metadata.get("record") and f.type in (int, "int"))

#: the summary keys that measure the machine rather than the run (they differ between two
#: runs of the same parameters)
TIMING_KEYS = ("wall_seconds", "realtime_factor")


@dataclass
class Result:
    scenario: Scenario
    signals: dict[str, list[float]]
    events: list
    summary: dict = field(default_factory=dict)


def simulate(sc: Scenario, sink=None, signals: bool = True) -> Result:
    """Run ``sc``; ``sink(k, t, out, sm)`` is called per sample if given (e.g. Rerun):
    the sample's index and time (s), the core's CoreOutput and the drive's sample.
    ``signals`` false: the result's signals are only what its summary reads (t, w_ref,
    w_hat, w_true; a study's runs keep their summaries alone, and recording every column
    was a fifth of such a run)."""
    drive_cfg = sc.drive_config()
    io = DriveIO(drive_cfg)
    core = ControlCore(sc.core)
    spec = sc.fault.spec()
    if spec is not None:
        io.faults.schedule(spec)
    h = sc.period
    n = int(round(sc.duration_s / h))
    sub = drive_cfg.plant.substep_us * 1e-6
    delay = round(sc.command_delay_us * 1e-6 / sub) * sub
    plant = io.plant
    # one flat list of the records' floats: no container per tick survives the tick (a
    # list of tuples would keep the garbage collector busy, measured 5 % of the run; floats
    # are not tracked), and extending it costs half what an array("d")'s conversions do
    rows: list[float] = []
    truth: list[float] = []
    wall0 = time.perf_counter()
    steps.run(io, core, n, h, delay, sc.r_drift, sc.duration_s, rows, truth, sink, signals)
    wall = time.perf_counter() - wall0
    done = len(truth)
    names = RECORD if signals else steps.SUMMARY_RECORD
    width = len(names)
    sig = {"t": summary.sample_times(done, h)}
    # the columns as strided slices of the flat rows: the same float objects, no
    # conversion (through numpy, 0.8 us a tick: a fifth of the compiled simulation)
    sig.update((name, rows[j::width]) for j, name in enumerate(names))
    for name in _INT_RECORD:  # floats like every column (the feedback mode is an int)
        if name in sig:
            sig[name] = summary.as_floats(sig[name])
    sig["w_true"] = truth
    res = Result(sc, sig, list(core.events))
    res.summary = summarise(sc, sig, res.events, wall, finite=done == n)
    if core.electrical_identified is not None:
        res.summary["rls_R_final"], res.summary["rls_Kb_final"] = core.electrical_identified
    res.summary["R_true_final"] = plant.R  # ohm: scaled, warmed, drifted
    if core.thermal is not None:
        res.summary["winding_T_final"] = core.thermal.T  # degC, the core's model
    return res


def summarise(sc: Scenario, sig: dict[str, list[float]], events: list, wall: float, finite: bool = True) -> dict:
    """The run's summary (smofc/sim/summary.py, compiled with the core)."""
    fault_at = sc.fault.at_s if sc.fault.kind not in ("none", "clear") else None
    return summary.summarise(sc.name, sc.fault.kind, fault_at, sc.settle_s, sc.period, sig, events, wall, finite)


def write_outputs(res: Result, out_dir: str | Path) -> None:
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    sig = res.signals
    cols = SIGNALS
    with open(d / "signals.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(len(sig["t"])):
            w.writerow([f"{sig[c][k]:.6g}" if c != "mode" else MODE_NAMES[int(sig[c][k])] for c in cols])
    summary = dict(res.summary)
    summary["events"] = [asdict(e) for e in res.events]
    (d / "summary.json").write_text(json.dumps(summary, indent=2))
