"""Ramp to a speed, inject a sensor fault, wait for the switch to the estimate, save the signals.

Run it beside a running stack (``scripts/demo.sh`` starts one, or ``smofc drive`` and
``smofc run``):

    python docs/examples/ramp_inject_csv.py --out signals.csv
"""

import argparse
import csv
import dataclasses
import time

from smofc.client import Client, Sample

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--channel", default="imdu", help="local bus channel (or a SocketCAN interface with --interface)")
ap.add_argument("--interface", default="localbus")
ap.add_argument("--node", type=int, default=1)
ap.add_argument("--out", default="signals.csv")
a = ap.parse_args()

with Client(interface=a.interface, channel=a.channel) as c:
    axis = c.status(a.node)
    print(f"axis {axis.node}: {axis.state}, mode {axis.mode}, {axis.w_meas_rpm} rpm")
    stream = c.signals(a.node)  # every tick from now on
    c.set_speed(200.0, profile="ramp_hold", ramp_s=1.0, node=a.node)
    c.wait_for(lambda axes: abs((axes[a.node].w_hat_rpm or 0.0) - 200.0) < 5.0, timeout=5.0)
    t_inject = time.time()
    c.inject("abrupt", node=a.node, magnitude_rpm=60.0)  # the encoder reads 60 rpm high
    c.wait_for(lambda axes: axes[a.node].mode == "ESTIMATED", timeout=2.0)
    time.sleep(0.5)  # half a second on the estimate
    c.inject("clear", node=a.node)
    samples: list[Sample] = []
    for s in stream:  # what has queued up since the ramp began, and no further
        samples.append(s)
        if s.t > t_inject + 0.5:
            break
    stream.close()
    # the tick the encoder went wrong (its residual past the threshold), and the switch
    onset = next(i for i, s in enumerate(samples) if s.t > t_inject and s.residual_rpm > s.threshold_rpm)
    switch = next(i for i, s in enumerate(samples) if s.mode == "ESTIMATED")
    print(f"on the estimate {switch - onset} samples after the fault showed")
    print(f"{len(samples)} samples, losses {stream.losses()}")

with open(a.out, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=[fl.name for fl in dataclasses.fields(Sample)])
    w.writeheader()
    w.writerows(dataclasses.asdict(s) for s in samples)
print(f"wrote {a.out}")
