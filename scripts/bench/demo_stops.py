"""How often `scripts/demo.sh` stops on this machine, per daemon configuration, as JSON.

Runs the demo ``--runs`` times for each variant, alternating (so that both see the same
minutes of this VM): the shipped ``configs/demo.yaml``, and the same with each
``--variant KEY=VALUE[,KEY=VALUE]`` merged in (a key ``drive:KEY`` goes to the drive's
config instead, e.g. ``realtime.priority=80,drive:realtime.priority=70``: the units'
scheduling). Per run: the SAFE_STOPs by cause, and the report's detection delay, RMS and
peak error, overruns and missed samples.

Usage: python scripts/bench/demo_stops.py [--runs 6] [--variant loop.missing_limit=3] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchout import emit  # noqa: E402
from smofc_common.config import deep_merge  # noqa: E402


def _config(variant: str, tmp: Path, n: int) -> tuple[Path, Path | None]:
    """The daemon's config (demo.yaml with the variant's keys) and the drive's (its
    ``drive:`` keys over the built-in defaults; None without any)."""
    cfg = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    drive: dict = {}
    for kv in filter(None, variant.split(",")):
        key, value = kv.split("=", 1)
        change: object = yaml.safe_load(value)
        to_drive = key.startswith("drive:")
        for part in reversed(key.removeprefix("drive:").split(".")):
            change = {part: change}
        if to_drive:
            drive = deep_merge(drive, change)
        else:
            cfg = deep_merge(cfg, change)
    p = tmp / f"variant{n}.yaml"
    p.write_text(yaml.safe_dump(cfg))
    d = None
    if drive:
        d = tmp / f"variant{n}-drive.yaml"
        d.write_text(yaml.safe_dump(drive))
    return p, d


def one(configs: tuple[Path, Path | None], out: Path) -> dict:
    config, drive = configs
    env = {**os.environ, "OUT": str(out), "CONFIG": str(config), "DRIVE_CONFIG": str(drive or "")}
    t = time.monotonic()
    r = subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh")], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    stops = [s for s in re.findall(r"SAFE_STOP: (\w+)", (out / "daemon.log").read_text()) if s != "shutdown"]
    rep = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return {"exit": r.returncode, "stops": stops, "wall_s": round(time.monotonic() - t, 1),
            **{k: rep.get(k) for k in ("delay_s", "error_rms_rpm", "error_peak_after_detection_rpm", "overruns",
                                       "missed_samples", "false_detections", "switches")}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=6, help="per variant (default: %(default)s)")
    ap.add_argument("--variant", action="append", default=[], help="KEY=VALUE[,KEY=VALUE] merged into demo.yaml")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    variants = ["", *a.variant]
    runs: dict[str, list] = {v or "shipped": [] for v in variants}
    with tempfile.TemporaryDirectory() as tmp:
        cfgs = [_config(v, Path(tmp), n) for n, v in enumerate(variants)]
        for i in range(a.runs):
            for n, v in enumerate(variants):
                runs[v or "shipped"].append(one(cfgs[n], Path(tmp) / f"run{n}-{i}"))
    summary = {k: {"runs": len(r), "stopped": sum(1 for x in r if x["stops"]),
                   "causes": sorted({c for x in r for c in x["stops"]})} for k, r in runs.items()}
    return emit({"date": time.strftime("%Y-%m-%d %H:%M"), "summary": summary, "runs": runs}, a.out)


if __name__ == "__main__":
    sys.exit(main())
