"""Summarise a demo recording (a python-can .log of the whole bus) with the DBC.

Usage: python scripts/demo_report.py RUN.log
Prints a short table: fault onset (from DRIVE_HEARTBEAT, +-0.1 s), detection (first
CTRL_STATUS in ESTIMATED), delay, switches to the estimate before the fault (false
detections), true-speed error against the reference after the ramp and after the
detection, SAFE_STOPs (CTRL_HEARTBEAT), and the loop's overruns and missed samples.
``--json FILE`` writes the same figures as JSON.
"""

from __future__ import annotations

import math
import sys

import can

from smofc_protocol.protocol import Codec


def main() -> int:
    codec = Codec()
    onset = detect = None
    hb = None
    w_ref = None
    err = []
    t0 = None
    running_at = None
    prev_mode = 0
    switches: list[float] = []
    err_after: list[float] = []
    safe_stops = 0
    prev_state = None
    args = sys.argv[1:]
    json_out = None
    if "--json" in args:
        i = args.index("--json")
        json_out = args[i + 1]
        del args[i:i + 2]
    for msg in can.LogReader(args[0]):
        d = codec.decode(msg)
        if d is None:
            continue
        name, v = d
        t0 = t0 if t0 is not None else msg.timestamp
        t = msg.timestamp - t0
        if name == "CTRL_HEARTBEAT":
            hb = v
            if running_at is None and v["state"] == 2:
                running_at = t
            if v["state"] == 3 and prev_state == 2 and v["reason"] != 6:  # SAFE_STOP, not the shutdown
                safe_stops += 1
            prev_state = v["state"]
        elif name == "DRIVE_HEARTBEAT" and onset is None and v["fault_kind"] != 0:
            onset = t
        elif name == "CTRL_STATUS":
            if v["mode"] == 1 and prev_mode == 0:
                switches.append(t)
                if onset is not None and detect is None:
                    detect = t
            prev_mode = v["mode"]
        elif name == "CTRL_SIGNALS":
            w_ref = v["w_ref"]
        elif name == "DRIVE_TRUTH" and w_ref is not None and running_at is not None and t > running_at + 3.0:
            err.append(v["speed_true"] - w_ref)
            if detect is not None:
                err_after.append(v["speed_true"] - w_ref)
    early = [x for x in switches if onset is None or x < onset]
    print(f"{'switches to the estimate':<34}{len(switches)} (before the fault: {len(early)} at "
          f"{[round(x, 2) for x in early]})")
    rms = math.sqrt(sum(e * e for e in err) / len(err)) if err else float("nan")
    peak = max((abs(e) for e in err), default=float("nan"))
    print(f"{'fault onset (s)':<34}{onset if onset is None else round(onset, 2)}")
    print(f"{'detected, ESTIMATED (s)':<34}{detect if detect is None else round(detect, 2)}")
    if onset is not None and detect is not None:
        print(f"{'detection delay (s)':<34}{detect - onset:.2f}   (paper, Sf 0.3 at 8 rpm: 4.2)")
    peak_after = max((abs(e) for e in err_after), default=float("nan"))
    print(f"{'true speed error RMS / peak (rpm)':<34}{rms:.2f} / {peak:.2f}")
    print(f"{'peak error after detection (rpm)':<34}{peak_after:.2f}")
    print(f"{'SAFE_STOPs':<34}{safe_stops}")
    if hb is not None:
        print(f"{'loop overruns / missed samples':<34}{hb['overruns']} / {hb['missed_samples']}")
    if json_out:
        import json

        with open(json_out, "w") as f:
            json.dump(
                {
                    "switches": len(switches),
                    "false_detections": len(early),
                    "onset_s": onset,
                    "detect_s": detect,
                    "delay_s": None if onset is None or detect is None else round(detect - onset, 3),
                    "error_rms_rpm": round(rms, 3),
                    "error_peak_rpm": round(peak, 3),
                    "error_peak_after_detection_rpm": round(peak_after, 3),
                    "safe_stops": safe_stops,
                    "overruns": hb["overruns"] if hb else None,
                    "missed_samples": hb["missed_samples"] if hb else None,
                },
                f,
                indent=2,
            )
    return 0 if detect is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
