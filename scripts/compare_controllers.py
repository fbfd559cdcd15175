"""ITSM against the paper's baselines (PI cascade, first-order SMC) after reconfiguration.

Runs the abrupt and incipient scenarios in lockstep for each controller and prints a
markdown table (and JSON with --json). Usage: python scripts/compare_controllers.py
"""

from __future__ import annotations

import json
import sys

from smofc.sim.scenario import set_key
from smofc.sim.lockstep import simulate
from smofc.sim.scenario import load_scenario

KEYS = ("detection_delay_s", "recovery_time_s", "post_fault_peak_deviation_rpm", "tracking_rms_after_detection_rpm",
        "tracking_rms_rpm")


def main() -> int:
    rows = []
    for scen in ("abrupt", "incipient"):
        for kind in ("itsm", "pi", "smc"):
            sc = set_key(load_scenario(scen), "controller.kind", kind)
            s = simulate(sc).summary
            rows.append({"scenario": scen, "controller": kind, **{k: s.get(k) for k in KEYS}})
    if "--json" in sys.argv:
        print(json.dumps(rows, indent=2))
        return 0
    print("| scenario | controller | detection delay (s) | recovery (s) | peak deviation (rpm) | RMS after detection "
          "(rpm) | RMS whole run (rpm) |")
    print("|---|---|---|---|---|---|---|")
    f = lambda v: "—" if v is None else f"{v:.2f}"  # noqa: E731
    for r in rows:
        print(f"| {r['scenario']} | {r['controller']} | {f(r['detection_delay_s'])} | {f(r['recovery_time_s'])} | "
              f"{f(r['post_fault_peak_deviation_rpm'])} | {f(r['tracking_rms_after_detection_rpm'])} | "
              f"{f(r['tracking_rms_rpm'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
