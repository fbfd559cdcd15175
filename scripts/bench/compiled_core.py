"""The compiled core against the interpreted one, side by side in one run (JSON).

Each path runs in a process of its own (SMOFC_CORE=python, SMOFC_CORE=compiled; the
build is scripts/build_core.py's):

- ``sim``: the lockstep simulator's real-time factor on one core, median of ``--repeat``
  runs of each scenario (the default configuration: fault-free and the reversal profile;
  with every signal, as `smofc sim` runs, and keeping only the summary's, as a study's
  runs do), and the CPU of one tick split into its parts, timed call by call over the fault-free
  run: the drive's sample (plant behind its sensors and fault stage), the control core
  (step and update), the plant (its sub-steps to the next sample) and the loop's own
  bookkeeping. The split's clock reads (~0.1 us each) are in it.
- ``--experiments``: `smofc experiment paper` and `smofc experiment robustness`, wall
  time on every core, and whether their results equal each other's and the committed
  reports' (docs/paper-report/results.json, docs/robustness-report/robustness.json) to
  the last bit, wall-time entries aside.

Targets: the simulator >= 500x real time per core; the robustness report < 60 s and the
paper's experiment < 20 s on both cores.
Usage: python scripts/bench/compiled_core.py [--repeat 5] [--experiments] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchout import emit  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PATHS = ("python", "compiled")
SCENARIOS = ("fault-free", "reversal")


def child(repeat: int) -> dict:
    """What one path measures, in this process (SMOFC_CORE set by the parent)."""
    sys.path.insert(0, str(ROOT))
    from hw.drive_io import DriveIO
    from smofc.sim.lockstep import simulate
    from smofc.sim.scenario import load_scenario
    from smofc_common import compiled
    from smofc_common.units import RAD_S_PER_RPM
    from smofc_daemon.core.core import ControlCore, record

    out: dict = {"active": compiled.active(), "scenarios": {}}
    for name, signals in [(n, True) for n in SCENARIOS] + [(f"{n}, summary only", False) for n in SCENARIOS]:
        factors = []
        for _ in range(repeat):
            s = simulate(load_scenario(name.split(",")[0]), signals=signals).summary
            factors.append(s["sim_seconds"] / s["wall_seconds"])
        out["scenarios"][name] = {"realtime_factor_median": round(statistics.median(factors), 1),
                                  "realtime_factor_max": round(max(factors), 1)}
    sc = load_scenario("fault-free")
    io, core = DriveIO(sc.drive_config()), ControlCore(sc.core)
    h, n = sc.period, int(round(sc.duration_s / sc.period))
    pc = time.perf_counter
    parts = dict.fromkeys(("sample", "core", "plant", "loop"), 0.0)
    rows: list[float] = []
    for k in range(n):
        a = pc()
        sm = io.sample()
        b = pc()
        o = core.step(k * h, sm.speed_meas * RAD_S_PER_RPM, sm.current)
        c = pc()
        io.plant.advance(o.V, h)
        d = pc()
        core.update()
        e = pc()
        rows.extend(record(o))
        f = pc()
        parts["sample"] += b - a
        parts["core"] += (c - b) + (e - d)
        parts["plant"] += d - c
        parts["loop"] += f - e
    out["us_per_tick"] = {k: round(v / n * 1e6, 2) for k, v in parts.items()}
    out["us_per_tick"]["total"] = round(sum(parts.values()) / n * 1e6, 2)
    return out


def experiment(kind: str, path: str, tmp: Path) -> dict:
    """`smofc experiment KIND` on every core under ``path``; its wall time and results."""
    out = tmp / f"{kind}-{path}"
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "smofc.cli", "experiment", kind, "--out", str(out)], cwd=ROOT, check=True,
                   env=dict(os.environ, SMOFC_CORE=path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.monotonic() - t0
    name = "results.json" if kind == "paper" else "robustness.json"
    return {"wall_s": round(wall, 1), "results": json.loads((out / name).read_text())}


def without_wall(d: object) -> object:
    """``d`` without its wall-time entries (they measure the machine, not the run)."""
    if isinstance(d, dict):
        return {k: without_wall(v) for k, v in d.items() if "wall" not in k and k != "realtime_factor"}
    if isinstance(d, list):
        return [without_wall(v) for v in d]
    return d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--experiments", action="store_true", help="also both experiments on both paths (~10 min)")
    ap.add_argument("--out")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.repeat)))
        return 0
    res: dict = {"target_realtime_factor": 500}
    for path in PATHS:
        r = subprocess.run([sys.executable, __file__, "--child", "--repeat", str(a.repeat)], cwd=ROOT, check=True,
                           env=dict(os.environ, SMOFC_CORE=path), capture_output=True, text=True)
        res[path] = json.loads(r.stdout)
        if res[path]["active"] != path:  # SMOFC_CORE=compiled without a build that runs
            raise SystemExit(f"the {path} core did not run ({res[path]['active']} did): scripts/build_core.py")
    py, cc = res["python"], res["compiled"]
    res["ratios_compiled_over_python"] = {
        **{f"realtime_factor_{s}": round(cc["scenarios"][s]["realtime_factor_median"]
                                         / py["scenarios"][s]["realtime_factor_median"], 2) for s in cc["scenarios"]},
        **{f"cpu_{k}": round(py["us_per_tick"][k] / cc["us_per_tick"][k], 2) for k in py["us_per_tick"]},
    }
    if a.experiments:
        committed = {"paper": json.loads((ROOT / "docs/paper-report/results.json").read_text()),
                     "robustness": json.loads((ROOT / "docs/robustness-report/robustness.json").read_text())}
        res["experiments"] = {"targets_wall_s": {"paper": 20, "robustness": 60}}
        with tempfile.TemporaryDirectory(prefix="smofc-compiled-") as tmp:
            for kind in ("paper", "robustness"):
                got = {path: experiment(kind, path, Path(tmp)) for path in PATHS}
                for path in PATHS:
                    res["experiments"][f"{kind}_{path}"] = {
                        "wall_s": got[path]["wall_s"],
                        "equals_committed": without_wall(got[path]["results"]) == without_wall(committed[kind])}
                res["experiments"][f"{kind}_compiled_equals_python"] = (
                    without_wall(got["compiled"]["results"]) == without_wall(got["python"]["results"]))
                res["experiments"][f"{kind}_speedup"] = round(got["python"]["wall_s"] / got["compiled"]["wall_s"], 2)
    return emit(res, a.out)


if __name__ == "__main__":
    raise SystemExit(main())
