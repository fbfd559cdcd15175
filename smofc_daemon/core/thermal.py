"""The winding's temperature from the heat it dissipates, and the resistance that goes with it.

Why: R of copper rises 0.393 %/K, and a small servo's winding heats fast: ~12 J/K of
copper at 16 W (4 A) warms 1.3 K/s, 0.5 %/s of R; 20 -> 120 degC is R +40 %, which biases
a fixed model's estimate by dR i / Kb, tens of rpm. The identifier (core/rls.py) sees R
only through the encoder's speed, so it must follow slowly (a sensor fault would be learnt
into R). The heat does not involve the speed sensor at all: it is the measured current
through the winding,

    C_th dT/dt = i^2 R(T) - (T - T_amb) / R_th,    R(T) = R_amb (1 + alpha (T - T_amb)),

so this model moves R as fast as the winding warms or cools, whatever the sensor reads
(also while the feedback runs on the estimate), and the identifier learns only what the
model gets wrong: R_amb, the resistance at ambient. Forward Euler at the loop's step:
h = 2 ms against R_th C_th = 96 s.
"""

from __future__ import annotations

import math

from smofc_daemon.core.config import ThermalModelConfig


class WindingTemperature:
    """State: T (degC), the winding's temperature. :meth:`update` per sample."""

    def __init__(self, cfg: ThermalModelConfig):
        self.cfg = cfg
        self.T = cfg.T_start if cfg.T_start is not None else cfg.T_amb
        self._amb, self._alpha = cfg.T_amb, cfg.alpha  # read every sample: kept at hand
        self._k_amb = 1.0 / cfg.R_th
        self._inv_c = 1.0 / cfg.C_th

    @property
    def factor(self) -> float:
        """R(T) / R_amb: what the winding's temperature does to its resistance."""
        return 1.0 + self._alpha * (self.T - self._amb)

    def update(self, i: float, R: float, h: float) -> None:
        """``h`` s at current ``i`` (A) through ``R`` (ohm, the resistance at T)."""
        self.T += h * (i * i * R - (self.T - self._amb) * self._k_amb) * self._inv_c

    def cool(self, duration: float) -> None:
        """``duration`` s without current (a stop at 0 V): the exact decay toward ambient."""
        if duration > 0.0:
            self.T = self._amb + (self.T - self._amb) * math.exp(-duration * self._k_amb * self._inv_c)
