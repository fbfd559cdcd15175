"""The drive emulator's configuration (``configs/drive.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from hw.plant import PlantParams
from hw.sensors import SensorParams
from smofc_common.config import DEFAULT_CAN, check_can_section, param

@dataclass
class DriveSection:
    cmd_timeout: float = param(0.02, "s", "no valid VOLTAGE_CMD for this long -> 0 V, WATCHDOG latched", gt=0, max=10)
    heartbeat_period: float = param(0.1, "s", gt=0, max=10)
    allow_fault_injection: bool = param(True, doc="honour FAULT_INJECT frames")
    accept_remote_commands: bool = param(True, doc="obey CTRL_COMMAND CLEAR / ESTOP frames (refused ones are counted)")
    send_truth: bool = param(True, doc="send DRIVE_TRUTH (simulation only)")
    realtime_priority: int = param(0, "", "SCHED_FIFO priority (0: normal scheduling, the measured best on our 2-vCPU "
                                          "VM; docs: Performance)", min=0, max=99)
    cpus: list[int] = param([], "", "CPU affinity of the drive process (empty: all)")
    nice: int = param(-10, "", "CFS nice value with normal scheduling (a start-up burst of another process must not "
                               "starve the drive)", min=-20, max=19)
    spin_us: float = param(
        0.0, "us", "busy-poll this long before each expected SYNC (0: always sleep)", min=0, max=2000
    )
    presync_us: float = param(2000.0, "us", "latch the next sample (integrate the plant up to the next SYNC's instant) "
                              "once the cycle's command is in and the SYNC is due within this long: 2000 at 500 Hz = "
                              "in "
                              "the command's own wake-up; a frame of another kind arriving in between acts at most "
                              "this "
                              "late. Smaller: one more wake-up a period (measured: 10x the overruns beside a bursty "
                              "neighbour, docs: Performance)", min=0, max=100000)
    yield_after_answers: bool = param(True, doc="sched_yield() right after the SYNC's answers, so that a controller "
                                      "sharing this CPU reads them before our bookkeeping runs (docs: Performance)")


@dataclass
class DriveConfig:
    can: dict = param(DEFAULT_CAN, doc="keyword arguments of can.Bus")
    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    drive: DriveSection = field(default_factory=DriveSection)

    def validate(self, prefix: str) -> None:
        check_can_section(self.can)
