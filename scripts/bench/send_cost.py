"""What one frame send costs the sender on this machine, peer sleeping vs polling (JSON).

Evidence for the execution-time budget: every tick sends SYNC and VOLTAGE_CMD to
the drive, so the tick can be no faster than two sends. A peer process either sleeps in
``recv`` (the send has to wake it) or polls with ``recv(0)``. The sender sleeps 2 ms
between sends as the loop does, then sends once and waits for the answer.

Usage: python scripts/bench/send_cost.py [--n 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

PEER = """
import can, os
poll = os.environ["PEER_POLL"] == "1"
b = can.Bus(interface="localbus", channel="x")
while True:
    m = b.recv(0.0 if poll else 1.0)
    if m is None:
        continue
    if m.arbitration_id == 0x7FF:
        break
    b.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
b.shutdown()
"""


def measure(poll: bool, n: int) -> dict:
    import can

    env = {**os.environ, "PEER_POLL": "1" if poll else "0"}
    peer = subprocess.Popen([sys.executable, "-c", PEER], env=env)
    time.sleep(1.0)
    bus = can.Bus(interface="localbus", channel="x")
    time.sleep(0.3)
    sync = can.Message(arbitration_id=0x80, data=bytes(2), is_extended_id=False)
    send, answer = [], []
    try:
        for _ in range(n):
            time.sleep(0.002)
            t = time.perf_counter_ns()
            bus.send(sync)
            t1 = time.perf_counter_ns()
            bus.recv(0.01)
            send.append((t1 - t) / 1e3)
            answer.append((time.perf_counter_ns() - t1) / 1e3)
    finally:
        bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
        peer.wait(10)
        bus.shutdown()

    def pct(xs):
        xs = sorted(xs)
        return {"p50_us": round(xs[len(xs) // 2], 1), "p99_us": round(xs[int(0.99 * len(xs))], 1)}

    return {"send": pct(send), "answer": pct(answer)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=3000)
    a = ap.parse_args()
    os.environ["SMOFC_BUS_DIR"] = tempfile.mkdtemp(prefix="smofc-sendcost-")
    print(json.dumps({"peer_sleeping": measure(False, a.n), "peer_polling": measure(True, a.n)}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
