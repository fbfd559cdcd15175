"""Simulation scenarios: {name, duration_s, seed, settle_s, drive, core, fault}, built-ins, YAML
files and ``--set`` overrides.

A scenario is built from the very dataclasses the two programs load: ``drive`` is the
drive emulator's :class:`hw.config.DriveConfig` (``configs/drive.yaml``'s shape) and
``core`` the daemon's :class:`smofc_daemon.core.config.CoreConfig` (``configs/default.yaml``'s
``core:``); ``fault`` names a row of :data:`hw.faults.FAULT_KINDS` and takes that row's
parameters. A new plant parameter or fault kind therefore reaches ``smofc sim`` with no
edit here.

Short keys: ``fdi.threshold_rpm``, ``reference.*``, ``controller.kind`` ... stand for
``core.<section>.*``; ``plant.*`` and ``sensors.*`` for ``drive.plant.*`` and
``drive.sensors.*``, with ``plant.r_scale`` (and the other ``*_scale`` factors) for
``drive.plant.scale.r_scale``; ``fault.<param>`` for ``fault.params.<param>``. YAML files
may use either form; :func:`canonical_key` is the one translation.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

from hw.config import DriveConfig
from hw.faults import FAULT_KINDS, RENAMED_PARAMS, FaultError, FaultSpec, defaults, make_fault
from hw.params import ScaleParams
from smofc_common.config import ConfigError, RenamedKey, deep_merge, from_dict, load_yaml, override, param, renamed
from smofc_daemon.core.config import CoreConfig
from smofc_protocol.addressing import MAX_NODE

#: every parameter name of some fault kind (a typo is an error; another kind's
#: parameter is kept for when ``fault.kind`` is switched to it)
_FAULT_PARAMS = {p.name for k in FAULT_KINDS.values() for p in k.params}


@dataclass
class FaultConfig:
    """The sensor fault of a run: a row of hw/faults.py FAULT_KINDS ('none': a healthy run).
    Parameters the scenario leaves out take the row's ``default``."""

    kind: str = param("none", choices=["none", *FAULT_KINDS])
    RENAMED: ClassVar[dict[str, str]] = {"at": "at_s"}

    at_s: float = param(10.0, "s", "start (plant time)", min=0)
    params: dict = param({}, doc="the kind's parameters by name (hw/faults.py: slope, u, magnitude, ...)")

    def validate(self, prefix: str) -> None:
        for k in self.params:
            key = f"{prefix}.{k}" if prefix else f"fault.{k}"
            if k in RENAMED_PARAMS:
                raise RenamedKey(key, RENAMED_PARAMS[k])
            if k not in _FAULT_PARAMS:
                raise ConfigError(f"{key}: unknown key (allowed: kind, at, {', '.join(sorted(_FAULT_PARAMS))})")
        try:
            self.spec()
        except FaultError as exc:  # "incipient.slope: ..." -> "fault.slope: ..."
            msg = str(exc)
            raise ConfigError(
                f"{prefix or 'fault'}.{msg.partition('.')[2] if msg.startswith(self.kind + '.') else msg}"
            ) from None

    def spec(self) -> FaultSpec | None:
        if self.kind == "none":
            return None
        names = {p.name for p in FAULT_KINDS[self.kind].params}
        given = {k: v for k, v in self.params.items() if k in names and v is not None}
        return make_fault(self.kind, {**defaults(self.kind), **given}, start=self.at_s)


@dataclass
class SimAxis:
    """One axis of a multi-axis scenario: its own plant, its core keys over the scenario's."""

    node: int = param(1, "", "the axis's node ID (names its outputs; seeds its sensors)", min=1, max=MAX_NODE)
    core: dict = param({}, doc="this axis's core: keys; the rest from the scenario's core: (its own preset: from it)")
    fault: dict = param({}, doc="this axis's fault: (empty: the scenario's)")


@dataclass
class Scenario:
    name: str = param("custom")
    RENAMED: ClassVar[dict[str, str]] = {"duration": "duration_s"}

    duration_s: float = param(20.0, "s", "simulated time", gt=0, max=36000)
    seed: int = param(1, "", "seed of the drive's sensors (sets drive.sensors.seed)", min=0)
    settle_s: float = param(3.0, "s", "metrics ignore the start-up before this", min=0)
    command_delay_us: float = param(500.0, "us", "sample -> VOLTAGE_CMD latency modelled (rounded to plant sub-steps; "
                                    "at most the period)", min=0, max=1_000_000)
    r_drift: float = param(0.0, "", "the true R changes linearly by this fraction over the run", min=-0.9, max=5)
    drive: DriveConfig = field(default_factory=DriveConfig)
    core: CoreConfig = field(default_factory=CoreConfig)
    fault: FaultConfig = field(default_factory=FaultConfig)
    axes: list[SimAxis] = param([], doc="independent axes, as the daemon's axes: (empty: one axis, node 1)")

    @property
    def period(self) -> float:
        return self.core.period_s

    def axis_scenarios(self) -> list[tuple[int, Scenario]]:
        """(node, the scenario of that axis alone) for each axis: its own plant, the seed
        ``seed + 1000 (node - 1)`` (node 1 the scenario's own), its core keys over the
        scenario's core (CoreConfig.for_axis), its fault or the scenario's."""
        if not self.axes:
            return [(1, self)]
        out: list[tuple[int, Scenario]] = []
        seen: set[int] = set()
        for i, ax in enumerate(self.axes):
            key = f"axes[{i}]"
            if ax.node in seen:
                raise ConfigError(f"{key}.node: {ax.node} is not allowed (allowed: a node no other axis has)")
            seen.add(ax.node)
            core = self.core.for_axis(ax.core, f"{key}.core")
            if core.period_s != self.core.period_s:
                raise ConfigError(f"{key}.core.period_s: {core.period_s!r} is not allowed (allowed: "
                                  f"{self.core.period_s!r}, core.period_s: one SYNC paces every axis)")
            fault = from_dict(FaultConfig, ax.fault, f"{key}.fault") if ax.fault else self.fault
            out.append((ax.node, dataclasses.replace(self, core=core, fault=fault, axes=[],
                                                     seed=self.seed + 1000 * (ax.node - 1))))
        return out

    def validate(self, prefix: str) -> None:
        if self.axes:
            for _node, one in self.axis_scenarios():
                one.validate(prefix)
            return
        sub = self.drive.plant.substep_us * 1e-6
        n = self.period / sub
        if abs(n - round(n)) > 1e-6:
            raise ConfigError(f"drive.plant.substep_us: {self.drive.plant.substep_us!r} is not allowed "
                              f"(allowed: a divisor of the period {self.period * 1e6:g} us)")
        if self.command_delay_us > self.period * 1e6 + 1e-6:
            # the lockstep applies each command within a period of its sample (at most at
            # the next sample: the default 500 us at 2 kHz)
            raise ConfigError(f"command_delay_us: {self.command_delay_us:g} is out of range "
                              f"(allowed: >= 0 and <= the period, {self.period * 1e6:g} us)")

    def drive_config(self) -> DriveConfig:
        """The drive as simulated: the scenario's seed, and the encoder's speed window
        one control period (as the DS1104's timer latches it)."""
        sensors = dataclasses.replace(self.drive.sensors, seed=self.seed, speed_window_s=self.period)
        return dataclasses.replace(self.drive, sensors=sensors)


#: What ``smofc sim`` changes from the two programs' defaults: a 500 us plant sub-step
#: (10x faster than the real-time drive's 50 us; tests/test_sim.py shows both agree).
SIM_DEFAULTS: dict[str, Any] = {"drive": {"plant": {"substep_us": 500.0}}}

#: the core's keys, and its renamed ones (refused naming the new name)
_CORE_SECTIONS = {f.name for f in dataclasses.fields(CoreConfig)} | set(renamed(CoreConfig))
_SCALES = {f.name for f in dataclasses.fields(ScaleParams)}


def canonical_key(key: str) -> str:
    """The full dotted key of a short one (see the module docstring); others unchanged."""
    head, _, rest = key.partition(".")
    if head in _CORE_SECTIONS:
        return f"core.{key}"
    if head == "plant" and rest:
        return f"drive.plant.scale.{rest}" if rest in _SCALES else f"drive.{key}"
    if head == "sensors":
        return f"drive.{key}"
    if head == "fault" and rest and rest.partition(".")[0] not in ("kind", "at_s", "at", "params"):
        return f"fault.params.{rest}"
    return key


def _flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and key not in ("fault.params", "drive.can"):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def canonical(data: dict) -> dict:
    """A scenario mapping with every short key put in its place."""
    out: dict = {}
    for key, v in _flatten(data).items():
        node = out
        *path, last = canonical_key(key).split(".")
        for p in path:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{key}: '{p}' has no sub-keys")
            node = nxt
        node[last] = v
    return out


#: Built-in scenarios (short keys). The fault parameters they leave out are the fault
#: table's defaults (incipient: Sf 0.3, U 1 rpm/s, the calibration of the paper's lost U).
BUILTIN: dict[str, dict[str, Any]] = {
    "fault-free": {"duration_s": 20.0},
    "abrupt": {"duration_s": 20.0, "fault": {"kind": "abrupt", "at_s": 10.0}},
    "incipient": {"duration_s": 15.0, "fault": {"kind": "incipient", "at_s": 5.0, "slope": 0.3, "u": 1.0}},
    "intermittent": {
        "duration_s": 20.0,
        "fault": {"kind": "intermittent", "at_s": 5.0, "magnitude_rpm": 30.0, "on_s": 0.3, "off_s": 1.5, "seed": 2},
    },
    "reversal": {
        "duration_s": 20.0,
        "reference": {"profile": "reversal", "speed_rpm": 500.0, "accel_rpm_s": 1000.0, "hold_s": 2.0},
        "fdi": {"threshold_rpm": 8.0},
    },
    "drift": {
        "duration_s": 60.0,
        "r_drift": 0.3,
        "plant": {"loads": [{"kind": "step", "at_s": 0.0, "magnitude": 0.03}]},
        "rls": {"enabled": True},
    },
}


def _build(data: dict) -> Scenario:
    return from_dict(Scenario, deep_merge(SIM_DEFAULTS, canonical(data)))


def load_scenario(name_or_file: str, preset: str | None = None, core: dict | None = None) -> Scenario:
    """A built-in or a YAML file; ``preset`` (smofc_daemon/core/presets.py) goes under the
    core keys the scenario gives (as ``core.preset`` in the file would); ``core``: keys of
    a controller's core section merged over the scenario's (``smofc sim --config``)."""
    if name_or_file in BUILTIN:
        data, where = canonical({"name": name_or_file, **BUILTIN[name_or_file]}), None
    elif name_or_file.endswith((".yaml", ".yml")):
        data, where = canonical(_file_data(name_or_file)), name_or_file
    else:
        raise ConfigError(f"scenario: {name_or_file!r} is not allowed (allowed: {', '.join(BUILTIN)} or a .yaml file)")
    if core:
        data["core"] = deep_merge(data.get("core", {}), core)
    if preset is not None:
        data.setdefault("core", {})["preset"] = preset
    try:
        return _build(data)
    except ConfigError as exc:
        msg = str(exc)
        if preset is not None and msg.startswith("core.preset"):
            raise ConfigError(f"--preset: {msg}") from None
        raise ConfigError(f"{where}: {msg}" if where else msg) from None


def _file_data(path: str) -> dict:
    """A scenario file's mapping, its ``base:`` built-in merged under it (canonical keys)."""
    data = load_yaml(path)
    base = data.pop("base", None)
    if base is not None and base not in BUILTIN:
        raise ConfigError(f"{path}: base: {base!r} is not allowed (allowed: {', '.join(BUILTIN)})")
    return deep_merge(canonical({"name": base, **BUILTIN[base]}), canonical(data)) if base is not None else data


def set_key(sc: Scenario, key: str, raw: str) -> Scenario:
    """``sc`` with the (short or full) dotted ``key`` set from the YAML scalar ``raw``;
    a bad key or value raises a one-line ConfigError naming the key as given."""
    full = canonical_key(key)
    try:
        if full == "core.preset":
            raise ConfigError(f"{key}: is set at load (allowed: --preset NAME, or core: {{preset: NAME}} in the "
                              "scenario file), so that it goes under the scenario's own keys")
        new = override(sc, full, raw)
        new.fault.validate("fault")
        new.validate("")
    except ConfigError as exc:
        msg = str(exc)
        if full != key and msg.startswith(full):
            msg = key + msg[len(full):]
        raise ConfigError(msg) from None
    return new


def to_plain(sc: Scenario) -> dict:
    return dataclasses.asdict(sc)
