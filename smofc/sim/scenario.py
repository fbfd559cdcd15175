"""Simulation scenarios: a typed tree, built-ins, YAML files and ``--set`` overrides."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hw.config import DriveConfig
from hw.faults import FAULT_KINDS, FaultSpec, make_fault
from hw.plant import FrictionParams, LoadEvent, PlantParams, ScaleParams
from hw.sensors import SensorParams
from smofc_common.config import ConfigError, deep_merge, from_dict, load_yaml, param
from smofc_daemon.core.config import (
    ControllerConfig,
    CoreConfig,
    FdiConfig,
    ModelParams,
    ObserverConfig,
    ReferenceConfig,
    RlsConfig,
)


@dataclass
class FaultScenario:
    """The sensor fault of a run (hw/faults.py kinds; 'none' for a healthy run)."""

    kind: str = param("none", choices=["none", *FAULT_KINDS])
    at: float = param(10.0, "s", min=0)
    slope: float = param(0.3, "1/s", "incipient Sf", gt=0, max=20)
    u: float = param(1.0, "rpm/s", "incipient U", min=-1e4, max=1e4)
    magnitude: float | None = param(None, "rpm", "abrupt offset (null: disconnect) / intermittent burst")
    on: float = param(0.3, "s", "intermittent mean burst", gt=0)
    off: float = param(1.0, "s", "intermittent mean gap", gt=0)
    rate: float = param(10.0, "rpm/s", "drift rate")
    g: float = param(0.5, "", "gain fault", min=0, max=10)
    rms: float = param(5.0, "rpm", "noise fault", min=0)
    seed: int = param(0, "", "intermittent burst seed", min=0)

    def spec(self) -> FaultSpec | None:
        k = self.kind
        if k == "none":
            return None
        p: dict[str, float] = {}
        if k == "abrupt" and self.magnitude is not None:
            p["offset"] = self.magnitude
        elif k == "incipient":
            p = {"slope": self.slope, "u": self.u}
        elif k == "intermittent":
            p = {"magnitude": self.magnitude if self.magnitude is not None else 30.0, "on": self.on, "off": self.off,
                 "seed": self.seed}
        elif k == "drift":
            p = {"rate": self.rate}
        elif k == "gain":
            p = {"g": self.g}
        elif k == "noise":
            p = {"rms": self.rms}
        return make_fault(k, p, start=self.at)


@dataclass
class PlantScenario:
    r_scale: float = param(1.0, "", "true R / nominal R", gt=0, max=10)
    l_scale: float = param(1.0, gt=0, max=10)
    k_scale: float = param(1.0, gt=0, max=10)
    j_scale: float = param(1.0, gt=0, max=10)
    b_scale: float = param(1.0, min=0, max=10)
    r_drift: float = param(0.0, "", "R changes linearly by this fraction over the run", min=-0.9, max=5)
    friction: bool = param(True)
    ripple: bool = param(True)
    loads: list[LoadEvent] = param([])
    current_noise_rms: float = param(0.005, "A", min=0)
    speed_noise_rms: float = param(0.0, "rpm", "white noise on the measured speed (noisy sensor)", min=0)
    substep_us: float = param(500.0, "us", "plant sub-step (the real-time drive uses 50; tests show both agree)", min=1, max=2000)
    command_delay_us: float = param(500.0, "us", "SYNC -> VOLTAGE_CMD latency modelled (rounded to sub-steps)", min=0, max=1900)


@dataclass
class Scenario:
    name: str = param("custom")
    duration: float = param(20.0, "s", gt=0, max=36000)
    seed: int = param(1, min=0)
    settle_s: float = param(3.0, "s", "metrics ignore the start-up before this", min=0)
    period: float = param(0.002, "s", gt=0, max=0.1)
    plant: PlantScenario = field(default_factory=PlantScenario)
    fault: FaultScenario = field(default_factory=FaultScenario)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    model: ModelParams = field(default_factory=ModelParams)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    fdi: FdiConfig = field(default_factory=FdiConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    rls: RlsConfig = field(default_factory=RlsConfig)

    def validate(self, prefix: str) -> None:
        sub = self.plant.substep_us * 1e-6
        n = self.period / sub
        if abs(n - round(n)) > 1e-6:
            raise ConfigError(f"plant.substep_us: {self.plant.substep_us!r} is not allowed (allowed: a divisor of the period {self.period * 1e6:g} us)")
        self.fault.spec()  # raises FaultError on bad parameters

    def core_config(self) -> CoreConfig:
        return CoreConfig(period=self.period, model=self.model, observer=self.observer, fdi=self.fdi,
                          controller=self.controller, rls=self.rls, reference=self.reference)

    def drive_config(self) -> DriveConfig:
        p = self.plant
        plant = PlantParams(
            scale=ScaleParams(p.r_scale, p.l_scale, p.k_scale, p.j_scale, p.b_scale),
            loads=copy.deepcopy(p.loads),
            substep_us=p.substep_us,
        )
        if not p.friction:
            plant.friction = FrictionParams(Tc=0.0, Ts=0.0)
        if not p.ripple:
            plant.ripple = []
        sensors = SensorParams(current_noise_rms=p.current_noise_rms, speed_noise_rms=p.speed_noise_rms, seed=self.seed,
                               speed_window=self.period)
        return DriveConfig(plant=plant, sensors=sensors)


#: U = 1 rpm/s calibrates the paper's lost U: the ideal-observer delay
#: ln(1 + thr Sf/U)/Sf is then 4.08 s at Sf = 0.3, thr = 8 rpm (paper: 4.2 s).
BUILTIN: dict[str, dict[str, Any]] = {
    "fault-free": {"duration": 20.0},
    "abrupt": {"duration": 20.0, "fault": {"kind": "abrupt", "at": 10.0}},
    "incipient": {"duration": 15.0, "fault": {"kind": "incipient", "at": 5.0, "slope": 0.3, "u": 1.0}},
    "intermittent": {"duration": 20.0, "fault": {"kind": "intermittent", "at": 5.0, "magnitude": 30.0,
                                                 "on": 0.3, "off": 1.5, "seed": 2}},
    "reversal": {"duration": 20.0, "reference": {"profile": "reversal", "speed_rpm": 500.0, "accel_rpm_s": 1000.0,
                                                 "hold_s": 2.0}, "fdi": {"threshold_rpm": 8.0}},
    "drift": {"duration": 60.0, "plant": {"r_drift": 0.3, "loads": [{"kind": "step", "at": 0.0, "magnitude": 0.03}]},
              "rls": {"enabled": True}},
}


def load_scenario(name_or_file: str) -> Scenario:
    if name_or_file in BUILTIN:
        return from_dict(Scenario, {"name": name_or_file, **BUILTIN[name_or_file]})
    if not name_or_file.endswith((".yaml", ".yml")):
        raise ConfigError(f"scenario: {name_or_file!r} is not allowed (allowed: {', '.join(BUILTIN)} or a .yaml file)")
    data = load_yaml(name_or_file)
    base = data.pop("base", None)
    if base is not None:
        if base not in BUILTIN:
            raise ConfigError(f"{name_or_file}: base: {base!r} is not allowed (allowed: {', '.join(BUILTIN)})")
        data = deep_merge({"name": base, **BUILTIN[base]}, data)
    try:
        return from_dict(Scenario, data)
    except ConfigError as exc:
        raise ConfigError(f"{name_or_file}: {exc}") from None


def to_plain(sc: Scenario) -> dict:
    return dataclasses.asdict(sc)
