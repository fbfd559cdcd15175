"""The lockstep simulator's per-sample loop, apart so that it is compiled with the core
(scripts/build_core.py): the drive's sample, the core's step, the plant to the next
sample with the command's delay, the core's update, the record. Everything around it
(set-up, summary, files) stays in lockstep.py."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hw.drive_io import DriveIO, Sample
from smofc_common.units import RAD_S_PER_RPM
from smofc_daemon.core.core import ControlCore, CoreOutput, record

#: ``sink(k, t, out, sample)``: called per sample when given (e.g. Rerun)
Sink = Callable[[int, float, CoreOutput, Sample], Any]
#: what a run records without its signals (``full`` false): the record's columns its
#: summary reads (smofc/sim/summary.py), beside the true speed
SUMMARY_RECORD = ("w_ref", "w_hat")


def run(io: DriveIO, core: ControlCore, n: int, h: float, delay: float, r_drift: float, duration: float,
        rows: list[float], truth: list[float], sink: Sink | None, full: bool = True) -> None:
    """``n`` samples of ``h`` s; the command reaches the plant ``delay`` s after its sample
    (a whole number of sub-steps); ``r_drift``: the resistance's relative drift over
    ``duration`` s. Appends each sample's ``record(out)`` to ``rows`` (``full`` false: its
    SUMMARY_RECORD only, a seventh of the floats to make and free) and its true speed (rpm)
    to ``truth``; stops after the first non-finite output."""
    plant = io.plant
    v_old = 0.0
    for k in range(n):
        t = k * h
        if r_drift:
            plant.set_resistance_scale(1.0 + r_drift * t / duration)
        sm = io.sample()
        out = core.step(t, sm.speed_meas * RAD_S_PER_RPM, sm.current)
        if not out.finite:
            break
        if delay > 0:
            plant.advance(v_old, delay)
            plant.advance(out.V, h - delay)
        else:
            plant.advance(out.V, h)
        v_old = out.V
        core.update()
        if full:
            rows.extend(record(out))
        else:
            rows.append(out.w_ref)
            rows.append(out.w_hat)
        truth.append(sm.speed_true)
        if sink is not None:
            sink(k, t, out, sm)
