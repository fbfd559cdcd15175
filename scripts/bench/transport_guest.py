"""SYNC -> both answers on vcan0 against the local bus, same host, same period, one run.

The stack (drive + daemon, the shipped configs with only ``can:`` swapped) runs for
``--seconds`` on each transport in turn, ``--rounds`` times, alternating, and the
daemon's own ``--stats-json`` gives what it measured: ``read`` (SYNC sent -> both
answers in), ``sync_to_cmd``, ``wake``, overruns and missed samples. Ratios are taken
per round (vcan0 / localbus) and their median is reported: a VM's speed drifts between
minutes, never within a round.

Where this kernel has no vcan (this VM), run it in the guest, whose absolute times mean
nothing (emulated, Python ~17x slower) but whose ratio does:

    scripts/vm/run.sh .venv/bin/python scripts/bench/transport_guest.py \\
        --out '$SMOFC_VM_OUT/transport.json'

``--period`` defaults to 20 ms in the guest (``SMOFC_GUEST=1``), the period it holds,
with the guest's settings of tests/test_socketcan.py (``GUEST_TIMING``), and to the
shipped 2 ms elsewhere. Prints JSON.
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

import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchout import emit  # noqa: E402  (this directory: sys.path[0] when run as a script)
from smofc_common.config import deep_merge  # noqa: E402
from smofc_common.procs import terminate  # noqa: E402
from tests.support.guest import GUEST_TIMING  # noqa: E402

SMOFC = [sys.executable, "-m", "smofc.cli"]
TRANSPORTS = {
    "localbus": {"interface": "localbus", "channel": "bench"},
    "vcan0": {"interface": "socketcan", "channel": "vcan0", "receive_own_messages": False},
}


def one_run(name: str, period: float, seconds: float, tmp: Path) -> dict:
    d = tmp / f"{name}-{time.monotonic_ns()}"
    d.mkdir()
    # at the guest's period, the guest's settings (tests/test_socketcan.py GUEST_TIMING)
    guest = deep_merge(GUEST_TIMING, {"drive": {"drive": {"cmd_timeout_s": max(0.02, 10 * period)}},
                                      "daemon": {"core": {"period_s": period},
                                                 "loop": {"collect_window_s": 0.6 * period}}})
    paths = {}
    for shipped, role in (("drive.yaml", "drive"), ("default.yaml", "daemon")):
        data = yaml.safe_load((ROOT / "configs" / shipped).read_text())
        data["can"] = dict(TRANSPORTS[name])
        if period != 0.002:
            data = deep_merge(data, guest[role])
        paths[role] = d / shipped
        paths[role].write_text(yaml.safe_dump(data))
    env = dict(os.environ, SMOFC_BUS_DIR=str(d / "bus"))
    logs = [open(d / "drive.log", "wb"), open(d / "daemon.log", "wb")]
    drive = subprocess.Popen(SMOFC + ["drive", "--config", str(paths["drive"])], stdout=logs[0],
                             stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    daemon = subprocess.Popen(SMOFC + ["run", "--config", str(paths["daemon"]), "--stats-json",
                                       str(d / "timing.json")], stdout=logs[1], stderr=subprocess.STDOUT, env=env,
                              cwd=ROOT)
    try:
        # from the daemon's RUNNING on (its log says so), then the measured stretch
        deadline = time.monotonic() + 600
        while b"WAIT_DRIVE -> RUNNING" not in (d / "daemon.log").read_bytes():
            if time.monotonic() > deadline or daemon.poll() is not None:
                raise RuntimeError(f"{name}: the stack did not start: {(d / 'daemon.log').read_text()[-2000:]}")
            time.sleep(0.2)
        time.sleep(seconds)
    finally:
        for p in (daemon, drive):
            terminate(p, 60.0)
    t = json.loads((d / "timing.json").read_text())
    tm = t["timing"]
    return {"read_p50_us": tm["read"]["p50_us"], "read_p99_us": tm["read"]["p99_us"],
            "sync_to_cmd_p50_us": tm["sync_to_cmd"]["p50_us"], "sync_to_cmd_p99_us": tm["sync_to_cmd"]["p99_us"],
            "wake_p99_us": tm["wake"]["p99_us"], "ticks": t["ticks"], "overruns": tm["overruns"],
            "missed_samples": t["counters"]["missed_samples"],
            "safe_stops": t["supervision"]["safe_stops"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    guest = os.environ.get("SMOFC_GUEST") == "1"
    ap.add_argument("--period", type=float, default=0.02 if guest else 0.002)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", help="also write the JSON here ($VARS expanded)")
    a = ap.parse_args()
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            order = ("localbus", "vcan0") if r % 2 == 0 else ("vcan0", "localbus")
            rounds.append({name: one_run(name, a.period, a.seconds, Path(tmp)) for name in order})
    ratio = {k: statistics.median(rd["vcan0"][k] / rd["localbus"][k] for rd in rounds if rd["localbus"][k])
             for k in ("read_p50_us", "read_p99_us", "sync_to_cmd_p50_us", "sync_to_cmd_p99_us")}
    out = {"where": "guest (emulated)" if guest else "native", "period_s": a.period, "seconds": a.seconds,
           "rounds": rounds, "vcan0_over_localbus_median": ratio}
    return emit(out, a.out)


if __name__ == "__main__":
    raise SystemExit(main())
