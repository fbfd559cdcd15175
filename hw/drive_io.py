"""What the drive's I/O board sees of the plant: the plant behind its sensors and the
sensor-fault stage. Shared by the drive node (real time) and the lockstep simulator,
so both sample the plant the same way."""

from __future__ import annotations

import random
from dataclasses import dataclass

from hw.config import DriveConfig
from hw.faults import SensorFaultChannel
from hw.plant import Plant
from smofc_common.units import RPM_PER_RAD_S
from hw.sensors import CurrentSensor, Encoder


@dataclass
class Sample:
    t: float  #: plant time, s
    count: int  #: encoder counter (unwrapped)
    speed_meas: float  #: rpm, after the fault stage
    current: float  #: A, measured
    speed_true: float  #: rpm
    voltage_applied: float  #: V
    current_limited: bool
    voltage_saturated: bool
    load_torque: float  #: N m


class DriveIO:
    def __init__(self, cfg: DriveConfig):
        self.cfg = cfg
        self.plant = Plant(cfg.plant)
        self.plant.keep_history(cfg.sensors.speed_window_s)
        self.encoder = Encoder(cfg.sensors.encoder_cpr)
        self.current_sensor = CurrentSensor(cfg.sensors, random.Random(cfg.sensors.seed))
        self.faults = SensorFaultChannel(seed=cfg.sensors.seed + 1)
        self._speed_rng = random.Random(cfg.sensors.seed + 2)  # apart: the current noise sequence stays

    def sample(self) -> Sample:
        p = self.plant
        st = p.state
        window = self.cfg.sensors.speed_window_s
        count, speed_rpm = self.encoder.sample(st.theta, p.theta_ago(window), window)
        if self.cfg.sensors.speed_noise_rms_rpm > 0:
            speed_rpm += self._speed_rng.gauss(0.0, self.cfg.sensors.speed_noise_rms_rpm)
        return Sample(st.t, count, self.faults.apply(st.t, speed_rpm), self.current_sensor.sample(st.i),
                      st.w * RPM_PER_RAD_S, p.voltage_applied, p.current_limited, p.voltage_saturated,
                      p.load_torque)
