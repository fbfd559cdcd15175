"""DriveNode logic with exact times (no process, no bus): the timing rules to the sub-step."""

from __future__ import annotations

import math

import pytest

from hw.config import DriveConfig
from hw.drive import DISABLED, ENABLED, ESTOP, FAULT, WATCHDOG, DriveNode
from hw.protocol import Codec, multiframe

C = Codec()


def frames_by_name(out):
    return {C.decode(m)[0]: C.decode(m)[1] for m in out}


def cycle(node: DriveNode, k: int, t: float, v: float | None, enable: int = 1):
    """SYNC at t, command 0.3 ms later (as a controller would); returns the answers."""
    out = frames_by_name(node.handle(C.encode("SYNC", counter=k & 0xFFFF), t))
    if v is not None:
        node.handle(C.encode("VOLTAGE_CMD", voltage=v, counter=k & 0xFFFF, enable=enable), t + 3e-4)
    node.poll(t + 3e-4)
    return out


def test_watchdog_at_the_default_20_ms():
    """0 V within cmd_timeout + one period of the last command, latched (the issue)."""
    node = DriveNode(DriveConfig())
    assert node.cfg.drive.cmd_timeout == 0.02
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
