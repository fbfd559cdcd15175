"""What overruns (skipped cycles) do to the stack's tracking, in exact time, as JSON.

The ControllerNode and the drive's own plant and sensors in lockstep (the suite's
NodeHarness, tests/node_harness.py: no bus, no sleeping), on the ramp to 100 rpm. Before
a tick, with probability ``--skip``, the loop "overran": 1 to ``--burst`` cycles pass
with no SYNC and no command, the drive holding its last voltage (what it does on the
bus), and the next sample closes that many periods. Reported per seed: the true speed's
mean, min and max from 5 s on, detections and the final state; for the native timing
(2 ms, 50 us sub-step) and the SocketCAN guest's (tests/test_socketcan.py GUEST_TIMING:
20 ms, 1 ms sub-step, its detector allowances), with and without the skips.

In the guest the loop overruns ~10 % of its cycles (daemon logs of the guest tests); at
20 ms a held command is 20-80 ms of one voltage on a winding with L/R = 10 ms.

Usage: python scripts/bench/skipped_cycles.py [--skip 0.1] [--burst 3] [--seeds 3] [--seconds 12] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchout import emit  # noqa: E402
from hw.config import DriveConfig  # noqa: E402
from smofc_common.config import from_dict  # noqa: E402
from smofc_daemon.daemon.config import DaemonConfig  # noqa: E402
from smofc_daemon.daemon.supervision import REASONS, RUNNING, STATE_NAMES  # noqa: E402
from tests.support.node_harness import NodeHarness  # noqa: E402

RPM_PER_RAD_S = 60 / (2 * math.pi)


def _timing(name: str) -> tuple[DaemonConfig, DriveConfig]:
    if name == "native":
        return DaemonConfig(), DriveConfig()
    from tests.support.guest import GUEST_TIMING

    daemon = {k: v for k, v in GUEST_TIMING["daemon"].items() if k != "realtime"}
    return from_dict(DaemonConfig, daemon), from_dict(DriveConfig, GUEST_TIMING["drive"])


def run(timing: str, skip: float, burst: int, seed: int, seconds: float) -> dict:
    cfg, dcfg = _timing(timing)
    rnd = random.Random(seed)
    h = NodeHarness(cfg, dcfg)
    period = cfg.core.period_s
    hb_every = max(1, round(0.1 / period))  # the drive's 10 Hz heartbeat
    h.run_until(lambda n: n.state == RUNNING, int(5.0 / period))
    k0, w, skipped = h.k, [], 0
    while (h.k - k0) * period < seconds:
        hb = False  # the drive's heartbeat does not wait for SYNC: one due meanwhile comes now
        if skip and rnd.random() < skip:
            n = rnd.randint(1, burst)
            for _ in range(n):
                hb |= h.k % hb_every == 0
                h.skip_cycle()
            skipped += n
        h.tick(heartbeat=hb or h.k % hb_every == 0)
        if (h.k - k0) * period >= 5.0:
            w.append(h.io.plant.state.w * RPM_PER_RAD_S)
    return {"timing": timing, "skip": skip, "burst": burst, "seed": seed, "skipped_fraction":
            round(skipped / (h.k - k0), 3), "mean_rpm": round(sum(w) / len(w), 2), "min_rpm": round(min(w), 1),
            "max_rpm": round(max(w), 1), "detections": h.node.counters.detections,
            "state": STATE_NAMES[h.node.state], "reason": REASONS[h.node.reason]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip", type=float, default=0.1, help="chance of an overrun before a tick (default: %(default)s)")
    ap.add_argument("--burst", type=int, default=3, help="cycles an overrun skips, at most (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=3, help="(default: %(default)s)")
    ap.add_argument("--seconds", type=float, default=12.0, help="after RUNNING (default: %(default)s)")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    rows = [run(timing, skip, a.burst, seed, a.seconds) for timing in ("native", "guest") for skip in (0.0, a.skip)
            for seed in range(1, a.seeds + 1)]
    return emit({"date": time.strftime("%Y-%m-%d %H:%M"), "runs": rows}, a.out)


if __name__ == "__main__":
    sys.exit(main())
