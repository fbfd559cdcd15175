"""Open-loop demo of the drive side (until the daemon lands): SYNC master at 500 Hz,
a constant voltage, an incipient sensor fault injected with `smofc inject`, a table.

Usage: python scripts/demo_open_loop.py [--channel imdu] [--volts 1.2] [--seconds 8]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time

import can

from hw.faults import incipient_offset
from hw.protocol import Codec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--channel", default="imdu")
    ap.add_argument("--volts", type=float, default=1.0)
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()
    codec = Codec()
    bus = can.Bus(interface="localbus", channel=args.channel)
    rows, t0, k = [], time.monotonic(), 0
    inj = None
    print(f"open loop at {args.volts} V; incipient fault Sf = 0.3 1/s, U = 1 rpm/s injected at t = 2 s")
    try:
        while (t := time.monotonic() - t0) < args.seconds:
            if inj is None and t >= 1.5:  # the CLI starts in ~0.5 s; the fault is timed by --at
                inj = subprocess.Popen([sys.executable, "-m", "smofc_daemon.cli", "inject", "incipient",
                                        "--slope", "0.3", "--u", "1.0", "--at", "0.5", "--can-channel", args.channel])
            bus.send(codec.encode("SYNC", counter=k & 0xFFFF))
            got = {}
            deadline = time.monotonic() + 0.0015
            while len(got) < 3 and (left := deadline - time.monotonic()) > 0:
                m = bus.recv(timeout=left)
                d = codec.decode(m) if m is not None else None
                if d and d[1].get("counter") == k & 0xFFFF:
                    got[d[0]] = d[1]
            bus.send(codec.encode("VOLTAGE_CMD", voltage=args.volts, counter=k & 0xFFFF, enable=1))
            if k % 500 == 0 and "DRIVE_TRUTH" in got and "DRIVE_ENCODER" in got:
                w, m = got["DRIVE_TRUTH"]["speed_true"], got["DRIVE_ENCODER"]["speed_meas"]
                rows.append((t, w, m, m - w, incipient_offset(0.3, 1.0, t - 2.0)))
            k += 1
            nxt = t0 + k * 0.002
            if (d := nxt - time.monotonic()) > 0:
                time.sleep(d)
    finally:
        for _ in range(3):
            bus.send(codec.encode("VOLTAGE_CMD", voltage=0.0, counter=k & 0xFFFF, enable=0))
        bus.shutdown()
        if inj is not None:
            inj.wait(timeout=10)
    print(f"{'t (s)':>6} {'w_true (rpm)':>13} {'w_meas (rpm)':>13} {'F (rpm)':>8} {'U/Sf(e^Sf t - 1)':>17}")
    for t, w, m, f, fm in rows:
        print(f"{t:6.2f} {w:13.2f} {m:13.2f} {f:8.2f} {fm:17.2f}")
    return 0 if rows and not any(math.isnan(r[1]) for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
