"""`smofc identify`'s experiments and analysis in lockstep with the drive's plant, with
samples lost as a loaded host loses them: the same step functions the daemon's shell runs
(``Experiments.step``, ``missing_sample_voltage``, ``analyse``), the bus and the clock
left out, so the losses are exact and repeatable.

On a tick without its samples the node sends ``missing_sample_voltage(last)``; the plant
runs that command for the period (each command at once: no latency); the next sample
comes with ``periods`` > 1. With 4 % of
the ticks lost (single ones and runs of up to 4, 20 ms) the identification must still
find the motor within the issue's bounds (tests/test_identify.py BOUNDS) and never pass
its current limit."""

from __future__ import annotations

import random

import pytest

from hw.config import DriveConfig
from smofc_common.config import from_dict
from smofc_common.units import RAD_S_PER_RPM
from smofc_daemon.core.config import CoreConfig
from smofc_daemon.identify.analysis import analyse
from smofc_daemon.identify.experiments import L_HALVES, Experiments, Limits
from tests.support.motors import check_accuracy, draw, plant_config

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

H = 0.002


def run(seed: int, loss: float, max_run: int = 4):
    """Identify motor ``seed`` of tests/test_identify.py's family, losing a share ``loss``
    of the ticks in runs of 1..``max_run``. Returns (the experiments, the analysis or the
    error it raised, the largest measured |current| A)."""
    f = draw(seed)
    drive = from_dict(DriveConfig, {**plant_config(f), "plant": {**plant_config(f)["plant"], "substep_us": 500.0},
                                    "sensors": {"seed": seed, "speed_window_s": H}})
    from hw.drive_io import DriveIO

    io = DriveIO(drive)
    exp = Experiments(CoreConfig(), Limits(), lambda _msg: None)
    rng = random.Random(100 + seed)
    lost_left, periods, v, i_max = 0, 1, 0.0, 0.0
    for k in range(int(90.0 / H)):
        sm = io.sample()
        i_max = max(i_max, abs(sm.current))
        if lost_left == 0 and rng.random() < loss / ((1 + max_run) / 2):
            lost_left = rng.randint(1, max_run)
        if lost_left > 0:  # the tick's samples never arrive: the node asks the core
            lost_left -= 1
            periods += 1
            v = exp.missing_sample_voltage(v)
        else:
            out = exp.step(k * H, sm.speed_meas * RAD_S_PER_RPM, sm.current, command_delay=0.0, periods=periods)
            periods = 1
            v = out.V
            if exp.failed or exp.finished:
                break
        io.plant.advance(v, H)
    assert exp.finished and exp.failed is None, exp.failed
    try:
        res = analyse(exp.rec.arrays(), exp.R, exp.V0, H, CoreConfig().model.L)
    except ValueError as exc:
        res = exc
    return exp, res, i_max


def as_result(m) -> dict:
    return {"params": {k: getattr(m, k).value for k in ("R", "L", "Kt", "Kb", "J", "B", "Tc")},
            "intervals": {k: getattr(m, k).interval for k in ("R", "L", "Kt", "Kb", "J", "B", "Tc")}}


@pytest.mark.parametrize("seed", [1, 2])
def test_lost_samples_leave_the_identification_within_its_bounds_and_its_current_limit(seed):
    exp, res, i_max = run(seed, loss=0.08)
    lost = exp.rec.tag.count("lost")
    assert lost > 0.01 * len(exp.rec.tag)  # the losses happened (gaps, each tagged once)
    assert not isinstance(res, Exception), res
    check_accuracy(as_result(res), draw(seed))
    # the governor's promise (0.9 of the limit, the rest for noise and one period of lag)
    assert i_max <= Limits().max_current, i_max
    # the L fit rests on its full count of halves free of gaps, whatever was lost
    assert len(res.data["L_segments"]) >= L_HALVES


def test_the_current_governor_takes_a_gap_as_the_ticks_it_spans():
    """V - e <= R 0.9 i_max with e the back-emf the last step measured: e = v - V0 - R i -
    L di/dt, and after a gap of 5 periods di/dt is di over 5 periods. Over one it is 5x
    too large: here -0.5 A in 10 ms through 12 mH is -0.6 V, read as -3 V, e comes out
    2.4 V high, and a command meant for 1.8 A drives 1.8 A + 2.4 V / R (3.7 A at the
    model's R)."""
    cfg = CoreConfig()
    exp = Experiments(cfg, Limits(), lambda _msg: None)
    m = cfg.model
    e_true = 5.0  # V: the rotor's back-emf, unchanged over the gap
    i0, i1 = 1.0, 0.5  # A: the current before the gap and now, settling at a held command
    v_held = e_true + m.R * i1 + m.L * (i1 - i0) / (5 * H)  # what held it there
    exp.rec.v[:], exp.rec.i[:] = [v_held, v_held], [i0, i0]
    exp._sample = (0.1, 0.0, i1, 5)  # this sample follows 4 lost ticks
    v = exp._governed(100.0, 0.0, i1)  # as much as the governor allows
    i_inf = (v - e_true) / m.R  # where the current heads at that command
    assert i_inf <= 0.9 * Limits().max_current + 1e-9, i_inf
