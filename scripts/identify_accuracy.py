"""How well `smofc identify` finds motors that are not the nominal one: for each seed a
`smofc drive` whose plant is scaled by factors drawn within +-30 % (R, L, Kt = Kb, J, B,
Coulomb and static friction: tests/test_identify.py's draw), then `smofc identify` over
the local bus. Prints JSON: per seed the factors, each parameter's error (%) and whether
the true value is inside the reported interval, the motor time, the derived allowance.

Usage: python scripts/identify_accuracy.py [--seeds 1 2 3 4 5] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.support.motors import BOUNDS, draw, plant_config, truth  # noqa: E402

SMOFC = [sys.executable, "-m", "smofc.cli"]


def one(seed: int, out: Path) -> dict:
    f = draw(seed)
    channel = f"acc{seed}{os.getpid()}"
    can = {"interface": "localbus", "channel": channel}
    d = out / f"seed{seed}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "drive.yaml").write_text(yaml.safe_dump({"can": can, **plant_config(f)}))
    (d / "cfg.yaml").write_text(yaml.safe_dump({"can": can}))
    env = {**os.environ, "SMOFC_BUS_DIR": str(d / "bus")}
    drive = subprocess.Popen(SMOFC + ["drive", "--config", str(d / "drive.yaml")], cwd=ROOT, env=env,
                             stdout=subprocess.DEVNULL, stderr=open(d / "drive.log", "wb"))
    try:
        time.sleep(1.5)
        t0 = time.monotonic()
        r = subprocess.run(SMOFC + ["identify", "--config", str(d / "cfg.yaml"), "--out", str(d / "id")], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=180)
        wall = time.monotonic() - t0
    finally:
        drive.terminate()
        drive.wait(10)
    if r.returncode != 0:
        return {"seed": seed, "exit": r.returncode, "error": r.stderr.strip().splitlines()[-1]}
    res = json.loads((d / "id" / "identification.json").read_text())
    true = truth(f)
    errs = {k: 100.0 * (res["params"][k] / true[k] - 1.0) for k in true}
    inside = {k: res["intervals"][k][0] <= true[k] <= res["intervals"][k][1] for k in true}
    return {"seed": seed, "exit": 0, "factors": {k: round(v, 4) for k, v in f.items()},
            "error_percent": {k: round(v, 3) for k, v in errs.items()}, "inside_interval": inside,
            "within_bounds": all(abs(errs[k]) <= 100 * b for k, b in BOUNDS.items()),
            "motor_s": round(res["duration_s"], 1), "wall_s": round(wall, 1),
            "cusum_drift_rpm": res["derived"]["fdi"]["cusum_drift_rpm"], "samples_lost": res["samples_lost"],
            "peak_current_a": res["limits"]["peak_current_a"], "peak_voltage_v": res["limits"]["peak_voltage_v"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="smofc-idacc-"))
    rows = [one(s, out) for s in args.seeds]
    ok = [r for r in rows if r["exit"] == 0]
    worst = {k: max(abs(r["error_percent"][k]) for r in ok) for k in BOUNDS} if ok else {}
    print(json.dumps({"runs": rows, "worst_error_percent": worst,
                      "all_inside": all(all(r["inside_interval"].values()) for r in ok),
                      "bounds_percent": {k: 100 * b for k, b in BOUNDS.items()}}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
