"""Send random CAN frames into a running stack, and say what each receiver should count.

A third node on the bus: frames on the given IDs with a random length (0-8) and random
payload, at a fixed rate. For each receiver it classifies what it sent with that
receiver's own decoder (smofc_protocol.protocol.Codec with the receiver's consumed IDs), so the
receiver's counters can be checked against it frame for frame: every frame either
decoded or counted as an error of one kind, none lost, none counted twice.

Usage: python scripts/fuzz_bus.py --channel CH [--frames 100000] [--rate 10000]
       [--ids all|used|unused|NAME,NAME] [--wrong-length] [--seed 1] [--send-timeout 2]
       [--report FILE.json]

A receiver whose queue is full (a process descheduled for a while on a loaded machine)
makes the fuzzer wait up to --send-timeout s for room rather than lose the frame, so the
"frame for frame" accounting does not depend on how busy the machine is; the rate is
then a ceiling. Frames still lost after that wait are in the report's bus.tx_dropped.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from hw.drive import CONSUMED as DRIVE_CONSUMED  # noqa: E402
from smofc_protocol.protocol import Codec, bus_counters  # noqa: E402
from smofc_common.rtclock import sleep_until_ns  # noqa: E402
from smofc_daemon.daemon.node import CONSUMED as DAEMON_CONSUMED  # noqa: E402


def pick_ids(codec: Codec, which: str) -> list[int]:
    used = {codec.ids[n] for n in DRIVE_CONSUMED | DAEMON_CONSUMED}
    if which == "all":
        return sorted(codec.ids.values())
    if which == "used":
        return sorted(used)
    if which == "unused":
        # known IDs nobody in the stack consumes, and IDs the DBC does not know
        return sorted(set(codec.ids.values()) - used) + [0x7FF, 0x123, 0x5A5]
    return sorted(codec.ids[n.strip()] for n in which.split(","))


def well_formed(m, rng: random.Random) -> bytes | None:
    """A frame of message ``m`` with random in-range values (None for multiplexed ones:
    those get random bytes of the right length)."""
    if m.is_multiplexed():
        return bytes(rng.getrandbits(8) for _ in range(m.length))
    values = {}
    for sg in m.signals:
        if sg.choices:
            values[sg.name] = int(rng.choice(list(sg.choices)))
        elif sg.minimum is not None and sg.maximum is not None:
            v = rng.uniform(sg.minimum, sg.maximum)
            values[sg.name] = round((v - sg.offset) / sg.scale) * sg.scale + sg.offset
            values[sg.name] = min(max(values[sg.name], sg.minimum), sg.maximum)
        else:
            values[sg.name] = 0
    try:
        return bytes(m.encode(values, scaling=True, strict=True))
    except Exception:  # noqa: BLE001 - an edge value cantools refuses: random bytes instead
        return None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--channel", required=True)
    ap.add_argument("--interface", default="localbus")
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--rate", type=float, default=10_000.0, help="frames per second")
    ap.add_argument("--ids", default="all")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--valid-fraction", type=float, default=0.0,
                    help="share of frames that are well formed (right length, every signal in range, random "
                         "values): these get past the decoder and test what the nodes do with them")
    ap.add_argument("--wrong-length", action="store_true",
                    help="malformed frames only: random payloads of any length 0-8 but the DBC's for the ID")
    ap.add_argument("--send-timeout", type=float, default=2.0,
                    help="s to wait for room in a full receiver's queue (0: drop at once)")
    ap.add_argument("--report", help="write the JSON report here (else stdout)")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    ref = Codec()
    ids = pick_ids(ref, a.ids)
    oracles = {"drive": Codec(accept=DRIVE_CONSUMED), "daemon": Codec(accept=DAEMON_CONSUMED)}
    bus = can.Bus(interface=a.interface, channel=a.channel)
    time.sleep(0.3)  # the others connect back to us
    sent_by_id: dict[str, int] = {}
    targets: dict[int, int] = {}  #: decoded CTRL_COMMANDs by target (0 ALL, 1 CTRL, 2 DRIVE)
    batch = max(1, int(a.rate / 1000))  # frames per millisecond
    t_next = time.monotonic_ns()
    t0 = time.monotonic()
    n = 0
    while n < a.frames:
        for _ in range(min(batch, a.frames - n)):
            arb = rng.choice(ids)
            data = None
            if arb in ref.by_id and rng.random() < a.valid_fraction:
                data = well_formed(ref.by_id[arb], rng)
            if data is None:
                n_bytes = rng.randint(0, 8)
                if a.wrong_length and arb in ref.by_id:
                    n_bytes = rng.choice([b for b in range(9) if b != ref.by_id[arb].length])
                data = bytes(rng.getrandbits(8) for _ in range(n_bytes))
            msg = can.Message(arbitration_id=arb, data=data, is_extended_id=False)
            bus.send(msg, timeout=a.send_timeout)
            for o in oracles.values():
                d = o.decode(msg)
                if d is not None and d[0] == "CTRL_COMMAND" and o is oracles["drive"]:
                    t = int(d[1]["target"])
                    targets[t] = targets.get(t, 0) + 1
            key = ref.by_id[arb].name if arb in ref.by_id else f"{arb:#x}"
            sent_by_id[key] = sent_by_id.get(key, 0) + 1
            n += 1
        # A ceiling, never a catch-up: after a wait for a late receiver (or our own
        # descheduling) the missed milliseconds are not sent in one burst onto the
        # receiver that was just behind.
        t_next = max(t_next + 1_000_000, time.monotonic_ns())
        sleep_until_ns(t_next)
    wall = time.monotonic() - t0
    report = {
        "frames": n, "seconds": round(wall, 2), "rate": round(n / wall, 1), "sent_by_id": sent_by_id,
        "expected": {name: {"codec_errors": {k: v for k, v in o.errors.items() if k != "unknown_id"},
                            "decoded": dict(o.decoded)} for name, o in oracles.items()},
        "ctrl_command_targets": {str(k): v for k, v in sorted(targets.items())},
        "bus": bus_counters(bus),
    }
    bus.shutdown()
    text = json.dumps(report, indent=2)
    if a.report:
        Path(a.report).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
