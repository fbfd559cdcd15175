"""The drive's sensors: quadrature encoder and armature-current ADC.

Defaults and their source:

* Encoder 40,000 counts/rev (a 10,000-line encoder read in 4x quadrature). Speed is
  the count difference over a fixed window ending at the sample (``speed_window_s``,
  default one 2 ms period), so at 2 ms one count is 0.75 rpm: finer than 1 rpm (the
  paper's 8 rpm threshold needs it), or quantisation alone would approach an 8 rpm threshold. A
  fixed window is what the DS1104's encoder interface, latched by its own 500 Hz
  timer, delivers; it keeps the quantisation independent of SYNC jitter.
* Current: the DS1104's 16-bit ADC over a +-10 A sensor range (0.31 mA per LSB) and
  5 mA RMS of white noise from the shunt amplifier; 5 mA is the figure the observer
  gains were chosen against (realistic, not optimistic).
"""

from __future__ import annotations

import math
import random

from hw.noise import Gauss
from hw.params import SensorParams


class Encoder:
    """Counts from shaft angle; speed from count differences (rpm)."""

    def __init__(self, cpr: int):
        self.cpr = cpr

    def count(self, theta: float) -> int:
        return math.floor(theta * self.cpr / (2.0 * math.pi))

    def sample(self, theta: float, theta_past: float, window: float) -> tuple[int, float]:
        """(count now, speed in rpm from the counts over the last ``window`` s)."""
        c = self.count(theta)
        return c, (c - self.count(theta_past)) / self.cpr * 60.0 / window


class CurrentSensor:
    """Noisy, quantised, clipped current measurement (A)."""

    def __init__(self, p: SensorParams, rng: random.Random):
        self.noise = p.current_noise_rms_a
        self.lsb = 2.0 * p.adc_full_scale_a / (1 << p.adc_bits)
        self.full_scale = p.adc_full_scale_a
        self.rng = rng
        self._gauss = Gauss(rng)  # rng.gauss's draws, compiled (hw/noise.py)

    def sample(self, i: float) -> float:
        x = i + (self._gauss.draw(0.0, self.noise) if self.noise > 0 else 0.0)
        x = max(-self.full_scale, min(self.full_scale - self.lsb, x))
        return round(x / self.lsb) * self.lsb


def wrap_signed(value: int, bits: int) -> int:
    """Two's-complement wrap of a counter to ``bits`` bits (the encoder register)."""
    m = 1 << bits
    v = value % m
    return v - m if v >= m >> 1 else v
