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
