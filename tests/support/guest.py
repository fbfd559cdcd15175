"""The SocketCAN guest's timing: its period and what scales with it (tests/test_socketcan.py's
docstring says why each), used by the guest's tests and by the benchmarks that model it."""

from __future__ import annotations

from tests.support.common import GUEST

#: the detector's allowances at the guest's period: the default's are drawn at 2 ms. The
#: simulator at the guest's timing (scripts/guest_detector.py: 20 ms, 1 ms sub-step, 4.3-14
#: ms latency, seeds 1-3, a sensor disconnected at 16 s and reconnected at 24 s): the
#: default raises none at 4.3 and 8 ms of latency, but 5-8 false alarms in the 16 s before
#: the fault at 14 ms (the guest's SYNC -> command reaches it) and re-admits the sensor
#: 0.6-4.0 s after it is back; these raise none at any of them and re-admit in 0.30-0.52 s,
#: the disconnect detected in one sample as with the default
GUEST_FDI = {"cusum_drift_rpm": 5.0, "fast_drift_rpm": 20.0}
#: the guest's period and what scales with it (module docstring); none natively
GUEST_TIMING = {
    "drive": {"drive": {"cmd_timeout_s": 0.6, "presync_us": 5000, "idle_step_us": 5000}, "realtime": {"priority": 70},
              "plant": {"substep_us": 1000}},
    "daemon": {"core": {"period_s": 0.02, "fdi": GUEST_FDI}, "loop": {"collect_window_s": 0.012, "missing_limit": 25,
                                                  "drive_heartbeat_timeout_s": 2.0},
               "realtime": {"priority": 80}},
}
PERIOD = 0.02 if GUEST else 0.002
#: the guest's test process (its taps) under SCHED_FIFO at this priority, below the stack's
#: (drive 70, daemon 80: it never delays them), its children back to normal scheduling
#: (SCHED_RESET_ON_FORK: a tool's start is not made real-time). A rig's bus logger beside a
#: real-time loop runs so too. At normal priority the tap shared what CPU the stack left
#: with each tool's ~20 s of imports and fell behind the bus: in runs of these tests it had
#: not read, within its waits, an ESTOP's SAFE_STOP heartbeat (sent 2.4 s after the stop),
#: an abrupt fault's switch (the daemon switched 54 ms after the injection and held 40 s)
#: nor an incipient fault's detection (30 s)
TAP_PRIORITY = 60


def tap_realtime() -> str:
    """Put this thread under SCHED_FIFO at TAP_PRIORITY, children reset; '' or the one line
    of why not."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(TAP_PRIORITY))
    except OSError as e:
        return f"the guest's taps stay under normal scheduling: SCHED_FIFO {TAP_PRIORITY} refused ({e})"
    return ""

