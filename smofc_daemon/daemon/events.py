"""The per-tick event codes the node reports and the telemetry ring carries (one place:
the node's EV_* and the ring's ``event`` column are both read from here)."""

from __future__ import annotations

#: code -> name: 0 none; a detection and a re-admission of the sensor (the detector's);
#: the loop leaving RUNNING for SAFE_STOP and entering RUNNING (the supervision's)
EVENT_CODES: tuple[str, ...] = ("", "detection", "readmission", "safe_stop", "running")
EV_NONE, EV_DETECTION, EV_READMISSION, EV_SAFE_STOP, EV_RUNNING = range(len(EVENT_CODES))
