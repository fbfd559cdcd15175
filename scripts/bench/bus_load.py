"""The bus load of N axes at the loop's rate on classic CAN, in bits with stuffing (JSON).

Each frame's length on the wire is computed bit by bit: SOF, the 11-bit ID, RTR, IDE, r0,
DLC, the data and the CRC-15 are built as the controller sends them, stuffed (a bit of the
opposite value after five equal ones), and the 13 bits that are never stuffed (CRC
delimiter, ACK slot and delimiter, end of frame, interframe space) added. Payloads are read
from a python-can log of the running stack (``--log``, e.g. scripts/demo.sh's out/demo/run.log)
or, without one, taken as the worst case (the stuffing bound 47 + 8n + floor((34 + 8n - 1) / 4)).

Per axis and tick: VOLTAGE_CMD, DRIVE_ENCODER, DRIVE_CURRENT (the control frames),
CTRL_STATUS and CTRL_SIGNALS every ``status_decimation`` ticks, DRIVE_TRUTH only in
simulation; per tick one SYNC for all; at 10 Hz each axis's six heartbeat and diagnostic
frames. A bus is taken as full at 80 % of its bit rate (arbitration and error frames need
the rest; CiA's usual planning figure is 70-80 %).

Usage: python scripts/bench/bus_load.py [--bitrate 1000000] [--rate-hz 500] [--max-axes 8]
           [--status-decimation 1] [--log FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from smofc_protocol.addressing import base_of  # noqa: E402
from smofc_protocol.protocol import Codec  # noqa: E402

CONTROL = ("VOLTAGE_CMD", "DRIVE_ENCODER", "DRIVE_CURRENT")
STATUS = ("CTRL_STATUS", "CTRL_SIGNALS")
PERIODIC = ("DRIVE_HEARTBEAT", "DRIVE_DIAG", "DRIVE_DIAG2", "CTRL_HEARTBEAT", "CTRL_TIMING", "CTRL_DIAG")
FULL = 0.8


def crc15(bits: list[int]) -> int:
    """The CAN CRC-15 (polynomial 0x4599) of a bit sequence."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of a classic standard data frame, stuffing and interframe space included."""
    bits = [0]  # SOF
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR, IDE, r0
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    c = crc15(bits)
    bits += [(c >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1  # the stuff bit starts a new run
    return len(bits) + stuffed + 13


def worst_bits(n_bytes: int) -> int:
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bitrate", type=int, default=1_000_000)
    ap.add_argument("--rate-hz", type=float, default=500.0)
    ap.add_argument("--max-axes", type=int, default=8)
    ap.add_argument("--status-decimation", type=int, default=1)
    ap.add_argument("--log", help="a python-can log of the running stack: its payloads' real stuffing")
    a = ap.parse_args()
    codec = Codec()
    bits: dict[str, float] = {name: worst_bits(codec.message(name).length) for name in codec.by_name}
    source = "worst case"
    if a.log:
        import can

        seen: dict[str, list[int]] = {}
        names = {codec.bases[n]: n for n in codec.by_name}
        for msg in can.LogReader(a.log):
            if msg.is_extended_id or msg.is_error_frame:
                continue
            name = names.get(base_of(msg.arbitration_id)) or names.get(msg.arbitration_id)
            if name:
                seen.setdefault(name, []).append(frame_bits(msg.arbitration_id, bytes(msg.data)))
        for name, xs in seen.items():
            bits[name] = sum(xs) / len(xs)
        source = f"mean of {sum(len(x) for x in seen.values())} frames of {a.log}"
    per_tick_axis = sum(bits[n] for n in CONTROL) + sum(bits[n] for n in STATUS) / a.status_decimation
    per_axis_bps = per_tick_axis * a.rate_hz + sum(bits[n] for n in PERIODIC) * 10.0
    sync_bps = bits["SYNC"] * a.rate_hz
    frames_axis = (len(CONTROL) + len(STATUS) / a.status_decimation) * a.rate_hz + len(PERIODIC) * 10
    rows = []
    for n in range(1, a.max_axes + 1):
        bps = sync_bps + n * per_axis_bps
        rows.append({"axes": n, "frames_per_s": round(a.rate_hz + n * frames_axis),
                     "bits_per_s": round(bps), "load": round(bps / a.bitrate, 3)})
    fits = int((FULL * a.bitrate - sync_bps) // per_axis_bps)
    out = {"bitrate": a.bitrate, "rate_hz": a.rate_hz, "status_decimation": a.status_decimation, "bits": source,
           "frame_bits": {n: round(b, 1) for n, b in sorted(bits.items())},
           "per_axis_bits_per_s": round(per_axis_bps), "sync_bits_per_s": round(sync_bps),
           "axes_within_80_percent": fits, "by_axes": rows}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
