"""The drive's physical parameters: the IMDU plant's (motor, friction, belt ripple, load
events, amplifier, winding temperature, the scale factors of robustness studies: the
``plant:`` section of the drive's config and of a scenario) and its sensors' (``sensors:``).
Units are SI unless a name says otherwise: V, A, ohm, H, N m, rad, rad/s, kg m^2, s.
``hw.plant`` and ``hw.sensors`` are what they parametrise; they live apart from them
because those are compiled (scripts/build_core.py) and these configuration dataclasses
stay plain Python (mypyc would keep their ``RENAMED`` ClassVar as a dataclass field).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from smofc_common.config import ConfigError, param
from smofc_common.nominal import nominal


@dataclass
class MotorParams:
    """Nominal electrical and mechanical constants (before scaling)."""

    R: float = param(nominal("R"), "ohm", "armature resistance at ambient temperature", gt=0)
    L: float = param(nominal("L"), "H", "effective armature inductance", gt=0)
    Kt: float = param(nominal("Kt"), "N m/A", "torque constant", gt=0)
    Kb: float = param(nominal("Kb"), "V s/rad", "back-emf constant", gt=0)
    J: float = param(nominal("J"), "kg m^2", "total inertia, rotor + belt + disc", gt=0)
    B: float = param(nominal("B"), "N m s/rad", "total viscous friction", min=0)


@dataclass
class FrictionParams:
    """Stribeck + Coulomb friction, smoothed through zero by tanh(w/eps)."""

    Tc: float = param(nominal("Tc"), "N m", "Coulomb friction", min=0)
    Ts: float = param(nominal("Ts"), "N m", "static (breakaway) friction", min=0)
    ws: float = param(0.5, "rad/s", "Stribeck velocity", gt=0)
    eps: float = param(nominal("friction_eps"), "rad/s", "zero-speed smoothing width", gt=0)


@dataclass
class RippleHarmonic:
    """One harmonic of position-dependent belt torque: a sin(n theta + phase)."""

    amplitude: float = param(0.0, "N m", min=0)
    cycles_per_rev: float = param(1.0, "1/rev", gt=0)
    phase: float = param(0.0, "rad")


@dataclass
class LoadEvent:
    """A load-torque event (opposing positive rotation when positive)."""

    kind: str = param("step", choices=["step", "pulse", "periodic"])
    RENAMED: ClassVar[dict[str, str]] = {"at": "at_s", "duration": "duration_s", "period": "period_s"}

    at_s: float = param(0.0, "s", "start time", min=0)
    magnitude: float = param(0.0, "N m")
    duration_s: float = param(0.1, "s", "pulse length", gt=0)
    period_s: float = param(1.0, "s", "period of a periodic load", gt=0)
    shape: str = param("sine", choices=["sine", "square"])


@dataclass
class AmplifierParams:
    """100 W linear amplifier: voltage rails and current limit."""

    RENAMED: ClassVar[dict[str, str]] = {"v_max": "max_voltage_v", "i_max": "max_current_a",
                                         "tau_current_limit": "current_limit_tau_s"}

    max_voltage_v: float = param(nominal("max_voltage_v"), "V", gt=0)
    max_current_a: float = param(nominal("max_current_a"), "A", gt=0)
    current_limit_tau_s: float = param(2e-4, "s", "time constant of the current-limit loop", gt=0)


@dataclass
class ThermalParams:
    """First-order winding temperature: C dT/dt = i^2 R - (T - T_amb)/R_th."""

    enabled: bool = param(True, doc="a winding warms: R follows its temperature")
    alpha: float = param(nominal("alpha"), "1/K", "copper resistance coefficient", min=0)
    R_th: float = param(nominal("R_th"), "K/W", "winding-to-ambient thermal resistance", gt=0)
    C_th: float = param(nominal("C_th"), "J/K", "winding heat capacity (~30 g of copper)", gt=0)
    T_amb: float = param(nominal("T_amb"), "degC")
    T_start: float = param(nominal("T_amb"), "degC", "initial winding temperature")


@dataclass
class ScaleParams:
    """Multiplicative factors for robustness studies (1 = nominal)."""

    r_scale: float = param(1.0, gt=0, max=10)
    l_scale: float = param(1.0, gt=0, max=10)
    k_scale: float = param(1.0, "", "scales Kt and Kb together", gt=0, max=10)
    j_scale: float = param(1.0, gt=0, max=10)
    b_scale: float = param(1.0, min=0, max=10)


def _default_ripple() -> list[RippleHarmonic]:
    # Pulley eccentricity once per revolution and a belt-tooth harmonic.
    return [RippleHarmonic(0.003, 1.0, 0.0), RippleHarmonic(0.0015, 20.0, 0.0)]


@dataclass
class PlantParams:
    motor: MotorParams = field(default_factory=MotorParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    ripple: list[RippleHarmonic] = field(default_factory=_default_ripple)
    loads: list[LoadEvent] = field(default_factory=list)
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    thermal: ThermalParams = field(default_factory=ThermalParams)
    scale: ScaleParams = field(default_factory=ScaleParams)
    substep_us: float = param(50.0, "us", "integration sub-step", min=1, max=2000)

    def validate(self, prefix: str) -> None:
        if self.friction.Ts < self.friction.Tc:
            key = f"{prefix}.friction.Ts" if prefix else "friction.Ts"
            raise ConfigError(f"{key}: {self.friction.Ts!r} is out of range (allowed: >= friction.Tc = "
                              f"{self.friction.Tc})")


@dataclass
class SensorParams:
    RENAMED: ClassVar[dict[str, str]] = {"speed_window": "speed_window_s", "current_noise_rms": "current_noise_rms_a",
                                         "speed_noise_rms": "speed_noise_rms_rpm", "adc_full_scale": "adc_full_scale_a"}

    encoder_cpr: int = param(40000, "counts/rev", min=100, max=10_000_000)
    speed_window_s: float = param(0.002, "s", "window of the count difference that gives speed", gt=0, max=1.0)
    current_noise_rms_a: float = param(0.005, "A", min=0)
    speed_noise_rms_rpm: float = param(0.0, "rpm", "white noise on the measured speed (a noisy speed sensor; 0: only "
                                               "quantisation)", min=0)
    adc_bits: int = param(16, "bit", min=8, max=24)
    adc_full_scale_a: float = param(10.0, "A", "current at ADC full scale (+-)", gt=0)
    seed: int = param(1, "", "seed of every random draw of the drive", min=0)
