"""The daemon's configuration (``configs/default.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from smofc_common.config import DEFAULT_CAN, check_can_section
from smofc_common.config import ConfigError, param
from smofc_daemon.core.config import CoreConfig


@dataclass
class LoopConfig:
    collect_window: float = param(0.0012, "s", "how long after SYNC the answers are awaited", gt=0, max=0.05)
    wake_early: float = param(
        0.0,
        "s",
        "sleep until this long before each deadline, then busy-wait to it: on a VM a "
        "core that "
        "slept runs the tick ~4x slower (measured); costs wake_early/period of a core",
        min=0,
        max=0.001,
    )
    spin_wait: bool = param(False, doc="busy-poll for the answers within the window (lower latency, ~15 % of a core)")
    missing_limit: int = param(
        10,
        "",
        "consecutive missing/stale samples -> SAFE_STOP, the last command held "
        "meanwhile (10: "
        "20 ms at 500 Hz, the drive's own watchdog; docs: the real-time daemon, Supervision)",
        min=1,
        max=1000,
    )
    drive_heartbeat_timeout: float = param(0.35, "s", "no DRIVE_HEARTBEAT for this long -> SAFE_STOP", gt=0, max=60)
    status_decimation: int = param(1, "", "CTRL_STATUS/CTRL_SIGNALS every N ticks", min=1, max=10000)
    start_ticks: int = param(50, "", "good samples in a row before RUNNING (at start and on clear)", min=1, max=100000)
    auto_recover: bool = param(False, doc="leave SAFE_STOP by itself once a transient cause is gone (samples missing, "
                               "drive heartbeat lost, the drive's watchdog after our own stall); ESTOP, non-finite "
                               "output, "
                               "implausible samples and a drive in ESTOP/FAULT always wait for an operator CLEAR")
    recover_holdoff: float = param(5.0, "s", "a SAFE_STOP within this long of an automatic recovery latches until an "
                                   "operator CLEAR (no flapping)", min=0, max=3600)
    restart_ramp_s: float = param(0.5, "s", "after a SAFE_STOP the reference is taken up again from the measured speed "
                                  "over this long (bumpless restart; 0: at once)", min=0, max=60)
    max_speed_rpm: float = param(6000.0, "rpm", "a measured speed beyond this is not physical (the motor's no-load "
                                 "speed is ~3,700 rpm at 24 V): the sample is dropped as implausible", gt=0, max=80000)
    max_current_a: float = param(10.0, "A", "a current beyond this is not physical (the ADC's full scale): the sample "
                                 "is dropped as implausible", gt=0, max=50)


@dataclass
class RealtimeConfig:
    priority: int = param(0, "", "SCHED_FIFO priority (0: normal scheduling; docs: Performance, why that is the "
                                 "default)", min=0, max=99)
    nice: int = param(-10, "", "CFS nice value with normal scheduling (another process's start-up burst must not "
                               "starve the loop)", min=-20, max=19)
    cpus: list[int] = param(
        [], "", "CPU affinity (empty: all); pin the daemon and the drive apart when spin_wait is on"
    )
    lock_memory: bool = param(False, doc="mlockall")
    timer_slack_ns: int = param(1000, "ns", min=1, max=10_000_000)


@dataclass
class SecurityConfig:
    accept_remote_reference: bool = param(True, doc="obey SPEED_REF frames")
    accept_remote_commands: bool = param(True, doc="obey CTRL_COMMAND CLEAR / ESTOP frames")


@dataclass
class TelemetryConfig:
    rerun: str = param("off", doc="off | spawn | connect[=URL] | serve[=HOST] | save=FILE.rrd (docs: Live view)")
    capacity: int = param(65536, "samples", "shared-memory ring between loop and telemetry process (131 s at 500 Hz)",
                          min=1024, max=1 << 22)
    batch: float = param(0.1, "s", "how often the telemetry process sends to Rerun", gt=0, max=5)
    sched_idle: bool = param(True, doc="run the telemetry process SCHED_IDLE: it only gets CPU nobody else wants, "
                             "so it can never delay the loop; on a saturated machine it drops (counted). false: "
                             "normal scheduling at `nice`, complete recordings under load at some cost to timing")
    nice: int = param(10, "", "nice value of the telemetry process when sched_idle is false", min=-20, max=19)
    ready_timeout: float = param(
        5.0,
        "s",
        "how long the loop waits for the telemetry process to start before its "
        "first deadline (then it runs without waiting; samples wait in the ring)",
        min=0,
        max=120,
    )

    def validate(self, prefix: str) -> None:
        from smofc_daemon.telemetry.rerun_sink import Spec, SpecError

        try:
            Spec.parse(self.rerun)
        except SpecError as exc:
            raise ConfigError(f"{prefix}.rerun: {exc}") from None


@dataclass
class DaemonConfig:
    can: dict = param(DEFAULT_CAN, doc="keyword arguments of can.Bus")
    loop: LoopConfig = field(default_factory=LoopConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    core: CoreConfig = field(default_factory=CoreConfig)

    def validate(self, prefix: str) -> None:
        check_can_section(self.can)

    @property
    def can_kwargs(self) -> dict[str, Any]:
        return dict(self.can)
