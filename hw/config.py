"""The drive emulator's configuration (``configs/drive.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hw.params import PlantParams, SensorParams
from smofc_common.config import DEFAULT_CAN, check_can_section, param
from smofc_protocol.addressing import MAX_NODE
from smofc_common.rt import KERNEL_TIMER_SLACK_NS, RealtimeConfig

@dataclass
class DriveSection:
    RENAMED: ClassVar[dict[str, str]] = {"cmd_timeout": "cmd_timeout_s", "heartbeat_period": "heartbeat_period_s",
                                         "realtime_priority": "realtime.priority", "cpus": "realtime.cpus",
                                         "nice": "realtime.nice"}

    # 1 answers on today's single-axis IDs + 1 (smofc_protocol.addressing)
    node: int = param(1, "", "this drive's node ID on the bus", min=1, max=MAX_NODE)
    cmd_timeout_s: float = param(0.02, "s", "no valid VOLTAGE_CMD for this long -> 0 V, WATCHDOG latched",
                                 gt=0, max=10)
    heartbeat_period_s: float = param(0.1, "s", "DRIVE_HEARTBEAT's period", gt=0, max=10)
    allow_fault_injection: bool = param(True, doc="honour FAULT_INJECT frames")
    accept_remote_commands: bool = param(True, doc="obey CTRL_COMMAND CLEAR / ESTOP frames (refused ones are counted)")
    send_truth: bool = param(True, doc="send DRIVE_TRUTH (simulation only)")
    # a frame sent to a polling process costs its sender no wake-up (docs: Performance)
    spin_us: float = param(0.0, "us", "busy-poll this long before each expected SYNC (0: always sleep)",
                           min=0, max=2000)
    # 2000 at 500 Hz: in the command's own wake-up; a frame of another kind arriving in between acts
    # at most this late. Smaller: one more wake-up a period (measured: 10x the overruns beside a
    # bursty neighbour, docs: Performance)
    presync_us: float = param(2000.0, "us", "latch the next sample once the cycle's command is in and the SYNC is "
                                            "due within this long", min=0, max=100000)
    # so that a controller sharing this CPU reads the answers before our bookkeeping runs
    yield_after_answers: bool = param(True, doc="sched_yield() right after the SYNC's answers")
    # the command in flight must still find the plant before its bus time; each step is a
    # wake-up: where commands take milliseconds to come (an emulated guest), a step a
    # fraction of the period keeps the drives from taking the CPUs with wake-ups
    idle_step_us: float = param(1000.0, "us", "awaiting the cycle's command, integrate the plant this far behind "
                                              "now, waking this often", gt=0, max=100000)


#: the drive's SCHED_FIFO priority: below the daemon's (smofc_daemon.daemon.config.DAEMON_PRIORITY)
DRIVE_PRIORITY = 70


@dataclass
class DriveConfig:
    can: dict[str, Any] = param(DEFAULT_CAN, doc="keyword arguments of can.Bus")
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    drive: DriveSection = field(default_factory=DriveSection)
    #: the daemon's shape; the drive keeps the kernel's timer slack, and runs SCHED_FIFO
    #: below the daemon that waits for its answers (as the systemd units)
    realtime: RealtimeConfig = field(default_factory=lambda: RealtimeConfig(priority=DRIVE_PRIORITY,
                                                                            timer_slack_ns=KERNEL_TIMER_SLACK_NS))

    def validate(self, prefix: str) -> None:
        check_can_section(self.can)
