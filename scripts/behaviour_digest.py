"""Digests of what the controller does, to compare two trees: same digests, same behaviour.

Two parts, each a sha256 (JSON on stdout):

- ``node``: the ControllerNode in exact time (tests/support/node_harness.py), 3,000 ticks
  with auto_recover off and on: missing samples, a sensor offset, the drive's own ESTOP,
  a lost bus, CLEARs and ESTOPs. Everything the node sent, its transitions and its stats.
- ``drive``: the DriveNode in exact time, 1,500 cycles: SYNCs with jitter, latched and
  at bus time, commands (stale, duplicate, enable off), a watchdog trip and its
  acknowledgement, ESTOP and CLEAR, an injected fault, malformed frames, heartbeats.
  Every frame it sent, its state each cycle and its stats.
- ``sim``: ``smofc sim`` on 8 scenario/part combinations (the paper preset, the threshold
  detector with the relative and the absolute threshold, a latched policy...): each run's
  signals.csv and summary.json without its wall-time lines.

Only keys and flags both trees of a structural change share are used. Usage, from a tree's
root: ``python scripts/behaviour_digest.py`` (``PYTHONPATH=TREE`` to digest another tree).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path.cwd()
sys.path.insert(0, str(ROOT))

SIMS = [
    ["abrupt", "--duration", "8"],
    ["incipient", "--duration", "12"],
    ["intermittent", "--duration", "10", "--preset", "paper"],
    ["reversal", "--duration", "10"],
    ["drift", "--duration", "10"],
    ["abrupt", "--duration", "8", "--set", "fdi.detector=threshold", "--set", "fdi.threshold_mode=relative"],
    ["incipient", "--duration", "12", "--set", "fdi.detector=threshold", "--set", "fdi.policy=robust",
     "--set", "fdi.threshold_mode=absolute"],
    ["abrupt", "--duration", "8", "--set", "fdi.latch=true", "--set", "fdi.debounce_s=0.01"],
]


def node_digest() -> str:
    from smofc_common.config import from_dict
    from smofc_daemon.daemon.config import DaemonConfig
    from tests.support.node_harness import NodeHarness

    h = hashlib.sha256()
    clear, estop = ("CTRL_COMMAND", {"command": 1, "target": 0}), ("CTRL_COMMAND", {"command": 2, "target": 0})
    for auto in (False, True):
        nh = NodeHarness(from_dict(DaemonConfig, {"loop": {"auto_recover": auto}}))
        for i in range(3000):
            kw: dict = {}
            if 600 <= i < 615:
                kw["speed"] = None
            if 900 <= i < 1100:
                kw["offset_rpm"] = 30.0
            if i == 1200:
                nh.drive_state = 3  # the drive's own ESTOP
            if i == 1260:
                nh.drive_state = 0
            if 1300 <= i < 1320:
                kw["bus_lost"] = True
            extra = [clear] if i in (1250, 1400, 1500, 2000, 2300) else [estop] if i in (1700, 2200) else []
            nh.tick(extra=extra, **kw)
        for part in (nh.sent, nh.node.transitions, nh.node.stats()):
            h.update(repr(part).encode())
    return h.hexdigest()


def drive_digest() -> str:
    import random

    from hw.config import DriveConfig
    from hw.drive import DriveNode
    from smofc_protocol.protocol import Codec, multiframe

    c = Codec()
    node = DriveNode(DriveConfig())
    rnd = random.Random(7)
    h = hashlib.sha256()

    def feed(frame, t: float) -> None:
        out = node.handle_frame(frame.arbitration_id, bytes(frame.data), 0, t)
        node.finish_sync()
        h.update(repr((round(t, 9), out)).encode())

    for k in range(1500):
        t = k * 0.002 + rnd.uniform(0.0, 3e-4)  # the master's wake-up jitter
        node.advance_idle(t - 2e-4)
        feed(c.encode("SYNC", counter=k & 0xFFFF), t)
        if not 700 <= k < 720:  # a silent controller: the watchdog trips
            enable = 0 if k in (720, 900) else 1
            feed(c.encode("VOLTAGE_CMD", voltage=6.0 * ((k // 150) % 3 - 1), counter=k & 0xFFFF, enable=enable),
                 t + 3e-4)
        if k % 97 == 5:
            feed(c.encode("VOLTAGE_CMD", voltage=1.0, counter=(k - 1) & 0xFFFF, enable=1), t + 4e-4)  # stale
        if k % 131 == 7:
            feed(c.encode("VOLTAGE_CMD", voltage=2.0, counter=k & 0xFFFF, enable=1), t + 5e-4)  # a duplicate
        if k == 400:
            for f in multiframe(c, "FAULT_INJECT", 3, {"kind": 1, "delay": 0.05}, []):
                feed(f, t + 6e-4)
        if k == 1000:
            feed(c.encode("CTRL_COMMAND", command=2, target=2), t + 6e-4)  # ESTOP
        if k == 1100:
            feed(c.encode("CTRL_COMMAND", command=1, target=0), t + 6e-4)  # CLEAR
        if k % 211 == 3:
            node.handle_frame(c.ids["SYNC"], b"\x01", 0, t + 7e-4)  # a SYNC of the wrong length
            node.handle_frame(0x7F3, bytes(8), 0, t + 7e-4)  # an id of nobody's
            node.handle_frame(c.ids["VOLTAGE_CMD"], bytes(8), 1, t + 7e-4)  # an extended frame
        node.advance_idle(t + 1.2e-3)
        h.update(repr((node.state, node.poll(t + 1.5e-3), node.next_deadline())).encode())
    h.update(repr(node.stats()).encode())
    return h.hexdigest()


def sim_digest() -> str:
    h = hashlib.sha256()
    with tempfile.TemporaryDirectory() as tmp:
        for i, args in enumerate(SIMS):
            out = Path(tmp) / f"r{i}"
            subprocess.run([sys.executable, "-m", "smofc.cli", "sim", *args, "--out", str(out)], check=True,
                           capture_output=True)
            summary = [ln for ln in (out / "summary.json").read_text().splitlines()
                       if "wall_seconds" not in ln and "realtime_factor" not in ln]
            h.update("\n".join(summary).encode())
            h.update((out / "signals.csv").read_bytes())
    return h.hexdigest()


if __name__ == "__main__":
    print(json.dumps({"node": node_digest(), "drive": drive_digest(), "sim": sim_digest()}))
