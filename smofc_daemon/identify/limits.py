"""What a commissioning run never exceeds (the one place of its defaults: the run, the
CLI's options and their help read them here)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Limits:
    max_current: float = 2.0  #: A: never beyond, in either direction
    max_voltage: float = 12.0  #: V
    max_speed_rpm: float = 1500.0  #: rpm
