"""The daemon's configuration (``configs/default.yaml``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

from smofc_common.config import DEFAULT_CAN, ConfigError, check_can_section, param
from smofc_protocol.addressing import MAX_NODE
from smofc_common.rt import RealtimeConfig
from smofc_daemon.core.config import CoreConfig


@dataclass
class LoopConfig:
    RENAMED: ClassVar[dict[str, str]] = {"collect_window": "collect_window_s", "wake_early": "wake_early_s",
                                         "drive_heartbeat_timeout": "drive_heartbeat_timeout_s",
                                         "recover_holdoff": "recover_holdoff_s"}

    collect_window_s: float = param(0.0012, "s", "how long after SYNC the answers are awaited", gt=0, max=0.05)
    # on a VM a core that slept runs the tick ~4x slower (measured); costs wake_early_s / period of a core
    wake_early_s: float = param(0.0, "s", "sleep until this long before each deadline, then busy-wait to it",
                                min=0, max=0.001)
    spin_wait: bool = param(False, doc="busy-poll for the answers within the window (lower latency, ~15 % of a core)")
    # 10: 20 ms at 500 Hz, as long as the drive's own watchdog waits (docs: the real-time daemon, Supervision)
    missing_limit: int = param(10, "", "consecutive missing or stale samples -> SAFE_STOP (the last command held "
                                       "meanwhile)", min=1, max=1000)
    drive_heartbeat_timeout_s: float = param(0.35, "s", "no DRIVE_HEARTBEAT for this long -> SAFE_STOP", gt=0, max=60)
    status_decimation: int = param(1, "", "CTRL_STATUS/CTRL_SIGNALS every N ticks", min=1, max=10000)
    start_ticks: int = param(50, "", "good samples in a row before RUNNING (at start and on clear)", min=1, max=100000)
    # which causes are transient: smofc_daemon/daemon/supervision.py CAUSES (the daemon guide's table)
    auto_recover: bool = param(False, doc="leave SAFE_STOP by itself once a transient cause is gone")
    recover_holdoff_s: float = param(5.0, "s", "a SAFE_STOP this soon after an automatic recovery latches (no "
                                               "flapping)", min=0, max=3600)
    restart_ramp_s: float = param(0.5, "s", "after a SAFE_STOP the reference rejoins from the measured speed over "
                                            "this long (0: at once)", min=0, max=60)
    # the motor's no-load speed is ~3,700 rpm at 24 V
    max_speed_rpm: float = param(6000.0, "rpm", "a measured speed beyond this is implausible (the sample is dropped)",
                                 gt=0, max=80000)
    # the ADC's full scale
    max_current_a: float = param(10.0, "A", "a measured current beyond this is implausible (the sample is dropped)",
                                 gt=0, max=50)
    # a machine's axes work together (a gantry, a belt line): one axis lost, the others stop
    stop_together: bool = param(True, doc="with several axes: any axis's SAFE_STOP stops every axis")


@dataclass
class SecurityConfig:
    accept_remote_reference: bool = param(True, doc="obey SPEED_REF frames")
    accept_remote_commands: bool = param(True, doc="obey CTRL_COMMAND CLEAR / ESTOP frames")


@dataclass
class TelemetryConfig:
    RENAMED: ClassVar[dict[str, str]] = {"batch": "batch_s", "ready_timeout": "ready_timeout_s"}

    rerun: str = param("off", doc="off | spawn | connect[=URL] | serve[=HOST] | save=FILE.rrd (docs: Live view)")
    capacity: int = param(65536, "samples", "shared-memory ring between loop and telemetry process (131 s at 500 Hz)",
                          min=1024, max=1 << 22)
    batch_s: float = param(0.1, "s", "how often the telemetry process sends to Rerun", gt=0, max=5)
    # SCHED_IDLE can never delay the loop; on a saturated machine it drops (counted). false: normal
    # scheduling at `nice`, complete recordings under load at some cost to timing
    sched_idle: bool = param(True, doc="run the telemetry process SCHED_IDLE (only CPU nobody else wants)")
    nice: int = param(10, "", "nice value of the telemetry process when sched_idle is false", min=-20, max=19)
    # then the loop runs without waiting; samples wait in the ring
    ready_timeout_s: float = param(5.0, "s", "how long the loop waits for the telemetry process to start",
                                   min=0, max=120)

    def validate(self, prefix: str) -> None:
        from smofc_daemon.telemetry.rerun_sink import Spec, SpecError

        try:
            Spec.parse(self.rerun)
        except SpecError as exc:
            raise ConfigError(f"{prefix}.rerun: {exc}") from None


@dataclass
class AxisConfig:
    """One axis: a drive's node ID and the core settings that differ from the top-level ``core:``."""

    node: int = param(1, "", "the axis's node ID: its drive's (smofc drive --node)", min=1, max=MAX_NODE)
    # checked as a core: section when the daemon's config is (DaemonConfig.validate)
    core: dict = param({}, doc="this axis's core: keys; the rest from the top-level core: (its own preset: from it)")


#: the daemon's SCHED_FIFO priority: above the drives' (hw.config.DRIVE_PRIORITY), as its unit's
DAEMON_PRIORITY = 80


@dataclass
class DaemonConfig:
    can: dict = param(DEFAULT_CAN, doc="keyword arguments of can.Bus")
    loop: LoopConfig = field(default_factory=LoopConfig)
    #: SCHED_FIFO 80, above the drive's 70 (the systemd unit's; docs: Performance)
    realtime: RealtimeConfig = field(default_factory=lambda: RealtimeConfig(priority=DAEMON_PRIORITY))
    security: SecurityConfig = field(default_factory=SecurityConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    core: CoreConfig = field(default_factory=CoreConfig)
    axes: list[AxisConfig] = param([], doc="the axes on one SYNC, by node (empty: one axis, node 1, the core: above)")

    def validate(self, prefix: str) -> None:
        check_can_section(self.can)
        self.axis_configs()

    def axis_configs(self) -> list[tuple[int, DaemonConfig]]:
        """(node, the config of that axis alone: its ``core``, ``axes`` empty) for each axis.
        An axis's core is the top-level ``core:`` with the axis's keys over it; an axis that
        names another preset starts from that preset. Bad keys are ConfigErrors under
        ``axes[i].core``."""
        if not self.axes:
            return [(1, self)]
        out: list[tuple[int, DaemonConfig]] = []
        seen: dict[int, int] = {}
        for i, ax in enumerate(self.axes):
            key = f"axes[{i}]"
            if ax.node in seen:
                raise ConfigError(f"{key}.node: {ax.node} is not allowed (allowed: a node no other axis has; "
                                  f"axes[{seen[ax.node]}] has it)")
            seen[ax.node] = i
            core = self.core.for_axis(ax.core, f"{key}.core")
            if core.period_s != self.core.period_s:
                raise ConfigError(f"{key}.core.period_s: {core.period_s!r} is not allowed (allowed: "
                                  f"{self.core.period_s!r}, core.period_s: one SYNC paces every axis)")
            out.append((ax.node, dataclasses.replace(self, core=core, axes=[])))
        return out

    @property
    def can_kwargs(self) -> dict[str, Any]:
        return dict(self.can)
