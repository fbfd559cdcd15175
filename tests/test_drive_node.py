"""DriveNode logic with exact times (no process, no bus): the timing rules to the sub-step."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hw.config import DriveConfig
from hw.drive import DISABLED, ENABLED, ESTOP, FAULT, WATCHDOG, DriveNode
from smofc_protocol.protocol import Codec, multiframe

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

C = Codec()


def frames_by_name(out):
    """Decoded frames by name; ``out`` holds Messages (handle) or (id, data) (heartbeat, poll)."""
    dec = [C.decode(m) if hasattr(m, "arbitration_id") else C.decode_frame(*m) for m in out]
    return {n: v for n, v in dec}


def cycle(node: DriveNode, k: int, t: float, v: float | None, enable: int = 1):
    """SYNC at t, command 0.3 ms later (as a controller would); returns the answers."""
    out = frames_by_name(node.handle(C.encode("SYNC", counter=k & 0xFFFF), t))
    if v is not None:
        node.handle(C.encode("VOLTAGE_CMD", voltage=v, counter=k & 0xFFFF, enable=enable), t + 3e-4)
    node.poll(t + 3e-4)
    return out


def test_watchdog_at_the_default_20_ms():
    """0 V within cmd_timeout_s + one period of the last command, latched (the issue)."""
    node = DriveNode(DriveConfig())
    assert node.cfg.drive.cmd_timeout_s == 0.02
    t_last = None
    for k in range(100):
        cycle(node, k, k * 0.002, 3.0)
        t_last = k * 0.002 + 3e-4
    volts = []
    for k in range(100, 130):
        out = cycle(node, k, k * 0.002, None)
        volts.append((k * 0.002, out["DRIVE_CURRENT"]["voltage_applied"]))
    for t, v in volts:
        if t < t_last + 0.02 - 1e-9:
            assert v == pytest.approx(3.0, abs=1e-3)
        if t >= t_last + 0.02 + 0.002:
            assert v == 0.0
    assert node.state == WATCHDOG and node.watchdog_trips == 1
    # enable = 1 alone keeps it latched; enable = 0 acknowledges; then enable = 1 drives
    cycle(node, 200, 0.4, 3.0)
    assert node.state == WATCHDOG and node.v_out == 0.0
    cycle(node, 201, 0.402, 0.0, enable=0)
    assert node.state == DISABLED
    cycle(node, 202, 0.404, 3.0)
    assert node.state == ENABLED and node.v_out == 3.0


def test_watchdog_is_judged_at_bus_time_not_read_time():
    """A drive that reads late must not trip on commands that were on the bus in time."""
    node = DriveNode(DriveConfig())
    for k in range(10):
        cycle(node, k, k * 0.002, 3.0)
    # 30 ms of frames read in one go after a stall: each at its own bus time
    for k in range(10, 25):
        cycle(node, k, k * 0.002, 3.0)
    assert node.state == ENABLED and node.watchdog_trips == 0


def test_estop_clear_and_nonfinite_plant():
    node = DriveNode(DriveConfig())
    cycle(node, 0, 0.0, 3.0)
    node.handle(C.encode("CTRL_COMMAND", command=2, target=2), 0.001)
    assert node.state == ESTOP and node.v_out == 0.0
    cycle(node, 1, 0.002, 3.0, enable=0)
    cycle(node, 2, 0.004, 3.0)
    assert node.state == ESTOP  # only CLEAR releases an ESTOP
    node.handle(C.encode("CTRL_COMMAND", command=1, target=1), 0.005)  # CLEAR for CTRL only
    assert node.state == ESTOP
    node.handle(C.encode("CTRL_COMMAND", command=1, target=0), 0.006)
    assert node.state == DISABLED
    node.plant.state.w = math.nan
    out = cycle(node, 3, 0.008, 3.0)
    assert node.state == FAULT and node.v_out == 0.0
    assert math.isfinite(out["DRIVE_ENCODER"]["speed_meas"])
    hb = frames_by_name(node.heartbeat(0.01))["DRIVE_HEARTBEAT"]
    assert hb["state"] == FAULT and hb["error_flags"] & 16


def test_injection_timing_and_refusal():
    node = DriveNode(DriveConfig())
    for f in multiframe(C, "FAULT_INJECT", 3, {"kind": 1, "delay": 0.1}, []):
        node.handle(f, 0.05)
    readings = [cycle(node, k, k * 0.002, 3.0)["DRIVE_ENCODER"]["speed_meas"] for k in range(200)]
    assert readings[70] > 0 and all(r == 0.0 for r in readings[76:])  # disconnect at t = 0.15 s
    cfg = DriveConfig()
    cfg.drive.allow_fault_injection = False
    node2 = DriveNode(cfg)
    for f in multiframe(C, "FAULT_INJECT", 3, {"kind": 1, "delay": 0.0}, []):
        node2.handle(f, 0.0)
    assert node2.counters.refused_inject == 1 and node2.faults.pending is None
    diag = frames_by_name(node2.heartbeat(0.1))["DRIVE_DIAG"]
    assert diag["refused_inject"] == 1


def test_same_seed_same_samples_other_seed_other_noise():
    def run(seed):
        cfg = DriveConfig()
        cfg.sensors.seed = seed
        node = DriveNode(cfg)
        return [cycle(node, k, k * 0.002, 3.0)["DRIVE_CURRENT"]["current"] for k in range(200)]

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_only_the_current_cycles_command_is_applied_and_feeds_the_watchdog():
    """CAN does not say who sent a frame: a VOLTAGE_CMD whose counter is not the latest
    SYNC's (late, replayed or forged) is counted and ignored, and it does not keep the
    watchdog from tripping."""
    node = DriveNode(DriveConfig())
    cycle(node, 5, 0.010, 2.0)
    assert node.state == ENABLED and node.v_out == 2.0
    node.handle(C.encode("VOLTAGE_CMD", voltage=12.0, counter=4, enable=1), 0.0105)  # last cycle's
    node.handle(C.encode("VOLTAGE_CMD", voltage=-9.0, counter=999, enable=1), 0.0106)  # foreign
    assert node.v_out == 2.0 and node.counters.stale_cmd == 2
    # a stream of foreign commands alone: the watchdog still trips 20 ms after the last real one
    t = 0.0103
    for j in range(40):
        node.handle(C.encode("VOLTAGE_CMD", voltage=5.0, counter=1000 + j, enable=1), t + j * 0.001)
        node.poll(t + j * 0.001)
    assert node.state == WATCHDOG and node.v_out == 0.0
    cycle(node, 6, 0.060, 0.0, enable=0)  # the real controller acknowledges with its own counter
    assert node.state == DISABLED


def _jittered_run(node: DriveNode, n: int, idle: bool, seed: int = 3, sample_at=None):
    """n cycles of a master whose SYNCs come 0-300 us after their 2 ms deadlines (a
    wake-up latency), commands 250-700 us after the SYNC with a varying voltage. With
    ``idle`` the shell's waits are played too: advance_idle after the command and at the
    wake-up time next_deadline() asks for. ``sample_at[k]``: hand SYNC k to the node at
    that time instead (a drive told when to sample). Returns the answers, the sample
    instants, and per SYNC how many sub-steps the SYNC itself integrated."""
    import random

    rng = random.Random(seed)
    answers, instants, work = [], [], []
    for k in range(n):
        t_sync = k * 0.002 + rng.uniform(0.0, 3e-4)
        if idle:
            wake = node.next_deadline()
            if wake < t_sync:
                node.advance_idle(wake)
        before = node.plant.state.t
        out = node.handle(C.encode("SYNC", counter=k & 0xFFFF), sample_at[k] if sample_at else t_sync)
        work.append(round((node.plant.state.t - before) / node.plant.h))
        answers.append([(m.arbitration_id, bytes(m.data)) for m in out])
        instants.append(node.last_sample_t)
        t_cmd = t_sync + rng.uniform(2.5e-4, 7e-4)
        node.handle(C.encode("VOLTAGE_CMD", voltage=6.0 + 4.0 * math.sin(k / 40.0), counter=k & 0xFFFF, enable=1),
                    t_cmd)
        if idle:
            node.advance_idle(t_cmd)
        node.poll(t_cmd)
    return answers, instants, work


def _arrivals(n: int, seed: int = 3) -> list[float]:
    """The SYNC arrival times _jittered_run uses (its random draws, replayed)."""
    import random

    rng = random.Random(seed)
    out = []
    for k in range(n):
        out.append(k * 0.002 + rng.uniform(0.0, 3e-4))
        rng.uniform(2.5e-4, 7e-4)
    return out


def test_samples_are_latched_on_the_sync_grid_while_the_drive_waits():
    """Once the SYNC clock is locked, the drive integrates and samples while it waits,
    at the SYNC grid's instants (the master's deadlines as the earliest SYNCs show them),
    and the SYNC only takes its counter: no sub-step on its path. The answers are the very
    bits a drive gives that is handed each SYNC at those instants (the plant's trajectory
    does not depend on when the work is done), and the instants are regular where the
    SYNCs' arrivals jitter by 300 us."""
    node = DriveNode(DriveConfig())
    ahead, instants, work = _jittered_run(node, 1500, idle=True)
    told, told_instants, _ = _jittered_run(DriveNode(DriveConfig()), 1500, idle=False, sample_at=instants)
    assert ahead == told and instants == told_instants
    assert node.counters.latched >= 1500 - 40  # all but the first SYNCs (the clock needs 16 to lock)
    assert max(work[40:]) == 0
    # on the grid: 2 ms apart, give or take the one sub-step (50 us) the instants are
    # rounded to, where the SYNCs' arrivals are 0-300 us late
    gaps = [b - a for a, b in zip(instants[100:], instants[101:])]
    assert sum(1 for g in gaps if abs(g - 0.002) <= 0.00005 + 1e-9) >= 0.98 * len(gaps)
    assert sum(1 for g in gaps if abs(g - 0.002) < 1e-9) > 0.85 * len(gaps)
    arrivals = [b - a for a, b in zip(_arrivals(1500)[100:], _arrivals(1500)[101:])]
    assert sum(1 for g in arrivals if abs(g - 0.002) <= 0.00005) < 0.5 * len(arrivals)
    _, _, lazy_work = _jittered_run(DriveNode(DriveConfig()), 200, idle=False)
    assert sum(lazy_work[40:]) / len(lazy_work[40:]) > 25  # without it: from the command to the SYNC


def test_a_sync_off_the_grid_is_counted_and_a_late_one_sampled_at_its_arrival():
    node = DriveNode(DriveConfig())
    for k in range(100):
        cycle(node, k, k * 0.002, 3.0)
        node.advance_idle(k * 0.002 + 3e-4)
    node.advance_idle(node.next_deadline())  # the latch before 0.2 s
    t_latch = node._latch[0]
    assert abs(t_latch - 0.2) < 1e-6 and node.plant.state.t <= t_latch
    cycle(node, 100, 0.2 - 2e-4, 3.0)  # a master 200 us early: answered from the latch, counted
    assert node.counters.early_syncs == 1 and node.last_sample_t == pytest.approx(0.2, abs=5e-5)
    node.advance_idle(node.next_deadline())
    cycle(node, 103, 0.2 + 3 * 0.002 + 1e-4, 3.0)  # the master overran two periods: sampled at its arrival
    assert node.counters.stale_latches == 1
    assert node.last_sample_t == pytest.approx(0.2061, abs=5e-5)


@pytest.mark.parametrize("idle_step_us", [1000.0, 5000.0])
def test_look_ahead_waits_for_the_cycles_command_and_stops_at_the_watchdog(idle_step_us):
    cfg = DriveConfig()
    cfg = dataclasses.replace(cfg, drive=dataclasses.replace(cfg.drive, idle_step_us=idle_step_us))
    node = DriveNode(cfg)
    step = idle_step_us * 1e-6
    for k in range(50):
        cycle(node, k, k * 0.002, 3.0)
    # SYNC 50 answered, its command not yet in: the plant stays idle_step_us behind now, and
    # the drive wakes again a step after that (the default 1 ms; the guest's 5 ms)
    node.handle(C.encode("SYNC", counter=50), 0.1)
    now = 0.1 + 1.9 * step
    node.advance_idle(now)
    assert now - step - node.plant.h - 1e-9 <= node.plant.state.t <= now - step + 1e-9  # within a sub-step
    assert node.next_deadline() == pytest.approx(min(node.plant.state.t + 2 * step, node.next_heartbeat))
    # no command for cmd_timeout_s: the look-ahead never integrates the old voltage past
    # the expiry (the watchdog cuts at its own time, exactly)
    t_last = 49 * 0.002 + 3e-4
    node.advance_idle(0.5)
    assert node.plant.state.t <= t_last + 0.02 + 1e-9
    node.poll(0.5)
    assert node.state == WATCHDOG
