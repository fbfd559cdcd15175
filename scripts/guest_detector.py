"""The detector at the SocketCAN guest's timing (20 ms period, 1 ms plant sub-step; the
guest's SYNC -> command latency 4-14 ms), lockstep with the default core: a sensor
disconnected at 16 s and reconnected at 24 s, at 100 rpm. Prints one JSON line per
(allowances, latency, seed): false alarms before the fault, the detection, the
re-admission after the reconnection and the events after it (false alarms again).

The default's allowances are drawn at 2 ms; at 20 ms they hold at 4.3 and 8 ms of
latency but raise false alarms every few seconds at 14 ms, which the guest's SYNC ->
command reaches; tests/test_socketcan.py's GUEST_TIMING takes its allowances from this
run.

    python scripts/guest_detector.py
    python scripts/guest_detector.py --set fdi.cusum_drift_rpm=3 --set fdi.fast_drift_rpm=12
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hw.drive_io import DriveIO
from hw.faults import FaultSpec
from smofc.sim.scenario import load_scenario, set_key
from smofc_common.units import RAD_S_PER_RPM
from smofc_daemon.core.core import ControlCore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project's tests/, not installed
from tests.support.guest import GUEST_FDI  # noqa: E402

FAULT_AT, RECONNECT_AT, DURATION = 16.0, 24.0, 60.0
GUEST = {"core.period_s": 0.02, "plant.substep_us": 1000}
#: what tests/test_socketcan.py runs the guest's detector with
GUEST_ALLOWANCES = {f"fdi.{k}": v for k, v in GUEST_FDI.items()}


def run(sets: dict, delay_us: float, seed: int) -> dict:
    sc = load_scenario("abrupt")
    for k, v in {**GUEST, "command_delay_us": delay_us, "seed": seed, "duration_s": DURATION, "fault.at_s": FAULT_AT,
                 **sets}.items():
        sc = set_key(sc, k, "null" if v is None else str(v))
    io, core = DriveIO(sc.drive_config()), ControlCore(sc.core)
    io.faults.schedule(sc.fault.spec())
    h, sub = sc.period, sc.drive_config().plant.substep_us * 1e-6
    delay = round(sc.command_delay_us * 1e-6 / sub) * sub  # as smofc.sim.lockstep does
    plant, v_old, reconnect = io.plant, 0.0, False
    for k in range(int(round(sc.duration_s / h))):
        t = k * h
        if not reconnect and t > FAULT_AT + 1.0:
            io.faults.schedule(FaultSpec("clear", RECONNECT_AT))  # after the fault took effect
            reconnect = True
        sm = io.sample()
        out = core.step(t, sm.speed_meas * RAD_S_PER_RPM, sm.current)
        plant.advance(v_old, delay)
        plant.advance(out.V, h - delay)
        v_old = out.V
        core.update()
    ev = [(e.kind, e.t) for e in core.fdi.events]
    det = [t for kind, t in ev if kind == "detection" and FAULT_AT <= t < RECONNECT_AT]
    back = [t for kind, t in ev if kind == "readmission" and t >= RECONNECT_AT]
    return {"sets": sets, "delay_us": delay_us, "seed": seed,
            "false_alarms_before": sum(kind == "detection" and t < FAULT_AT for kind, t in ev),
            "detection_delay_s": round(det[0] - FAULT_AT, 3) if det else None,
            "readmission_after_s": round(back[0] - RECONNECT_AT, 3) if back else None,
            "detections_after": sum(kind == "detection" and t > RECONNECT_AT for kind, t in ev)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="instead of the two compared")
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args()
    variants = [dict(s.split("=", 1) for s in a.set)] if a.set else [{}, GUEST_ALLOWANCES]
    for sets in variants:
        for delay_us in (4300.0, 8000.0, 14000.0):
            for seed in range(1, a.seeds + 1):
                print(json.dumps(run(sets, delay_us, seed)), flush=True)


if __name__ == "__main__":
    main()
