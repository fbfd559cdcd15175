"""The study file and its runs.

A study names a base scenario (a built-in or a scenario file), a core preset, fixed keys,
axes over any key ``smofc sim --set`` takes, and seeds per point::

    base: incipient                 # a built-in scenario or a scenario file
    preset: robust                  # the core preset (optional; robust is the default)
    duration_s: 20                  # s (optional)
    set: {fdi.detector: threshold}  # fixed keys (optional)
    axes:
      fdi.threshold_rpm: [6, 8, 12]                # a list
      fault.slope: {from: 0.3, to: 1.3, steps: 5}  # a range, both ends included
      plant.r_scale: {from: 0.8, to: 1.25, steps: 4, scale: log}
    seeds: 10                       # seeds 0..9 per point (or a list)
    metrics: [detection_delay_s]    # summary keys the figures show (optional)

Every run is built here, in the process that reads the study, through the simulator's own
scenario code (smofc/sim/scenario.py), so a bad key or value is found before anything runs
and named as the study file gives it. A run is identified by the hash of its full scenario
and of the simulator's source (:data:`CODE`): a run's result depends on nothing else, so
the hash is what ``--resume`` looks for.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from smofc.sim.lockstep import SUMMARY_KEYS, TIMING_KEYS
from smofc.sim.scenario import BUILTIN, Scenario, load_scenario, set_key, to_plain
from smofc_common.config import ConfigError, RenamedKey, load_yaml
from smofc_daemon.core.observer import check_gains
from smofc_daemon.core.presets import PRESETS

KEYS = ("name", "base", "preset", "duration_s", "set", "axes", "seeds", "metrics")
#: a study file's old keys and their new names (refused naming the new one)
RENAMED = {"duration": "duration_s"}
#: what the figures show when the study does not say
DEFAULT_METRICS = ("detection_delay_s", "false_alarms", "estimate_rms_rpm", "tracking_rms_rpm")
#: summary keys a figure can show: the numbers, without the machine's timings
METRIC_KEYS = tuple(k for k in SUMMARY_KEYS if k not in TIMING_KEYS and k not in ("scenario", "fault_kind"))
#: a study this large is a typo (1e6 runs of 20 s are 230 days of one core)
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class Axis:
    key: str  #: as the study gives it (short or full); the table's column name
    values: tuple


@dataclass(frozen=True)
class RunSpec:
    """One run: its place in the study (axis values, seed), its full scenario, its hash."""

    index: int
    point: tuple[tuple[str, Any], ...]
    seed: int
    scenario: Scenario
    digest: str


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    base: str
    preset: str
    duration_s: float
    sets: tuple[tuple[str, Any], ...]
    axes: tuple[Axis, ...]
    seeds: tuple[int, ...]
    metrics: tuple[str, ...]
    runs: tuple[RunSpec, ...]

    @property
    def points(self) -> list[tuple[tuple[str, Any], ...]]:
        return [
            tuple(zip((a.key for a in self.axes), vals)) for vals in itertools.product(*(a.values for a in self.axes))
        ]

    def plain(self) -> dict:
        """The study as resolved (ranges expanded): written beside the results."""
        return {"name": self.name, "base": self.base, "preset": self.preset, "duration_s": self.duration_s,
                "set": dict(self.sets), "axes": {a.key: list(a.values) for a in self.axes},
                "seeds": list(self.seeds), "metrics": list(self.metrics), "runs": len(self.runs), "code": CODE}


def _code_fingerprint() -> str:
    """A hash of the simulator's source: every module a lockstep run executes (the plant,
    sensors and faults, the control core, the scenario and the simulator, the shared
    config and protocol code) and the DBC. A changed algorithm changes every run's hash,
    so ``--resume`` never mixes results of two versions."""
    import hw
    import smofc.sim
    import smofc_common
    import smofc_daemon.core
    import smofc_protocol

    h = hashlib.sha256()
    for pkg in (hw, smofc.sim, smofc_common, smofc_daemon.core, smofc_protocol):
        root = Path(pkg.__file__).parent
        for p in sorted(root.rglob("*")):
            if p.suffix in (".py", ".dbc") and "__pycache__" not in p.parts:
                h.update(f"{pkg.__name__}/{p.relative_to(root)}".encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:16]


CODE = _code_fingerprint()


def run_digest(sc: Scenario) -> str:
    """The run's key: its full scenario (every plant, sensor, core and fault parameter,
    the seed and the duration) and the simulator's source."""
    blob = json.dumps({"scenario": to_plain(sc), "code": CODE}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _raw(value: Any) -> str:
    """A YAML value as the scalar text ``set_key`` takes (JSON is YAML)."""
    return json.dumps(value)


def _tidy(x: float) -> float:
    """A range's value without binary noise (0.55, not 0.5499999999999999): the table's
    column and the run's hash see the number a person would write."""
    return float(f"{x:.12g}")


def _axis_values(where: str, spec: Any) -> tuple:
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(f"{where}: [] is not allowed (allowed: a non-empty list, or {{from, to, steps}})")
        kinds = {
            "number" if isinstance(v, (int, float)) and not isinstance(v, bool) else type(v).__name__ for v in spec
        }
        if len(kinds) > 1:
            raise ConfigError(f"{where}: {spec!r} is not allowed (allowed: values of one kind, got "
                              f"{', '.join(sorted(kinds))})")
        if len(set(map(_raw, spec))) != len(spec):
            raise ConfigError(f"{where}: {spec!r} is not allowed (allowed: each value once)")
        return tuple(spec)
    if isinstance(spec, dict):
        extra = set(spec) - {"from", "to", "steps", "scale"}
        if extra:
            raise ConfigError(f"{where}.{sorted(extra)[0]}: unknown key (allowed: from, to, steps, scale)")
        for k in ("from", "to", "steps"):
            if k not in spec:
                raise ConfigError(f"{where}.{k}: missing (allowed: a range is {{from, to, steps[, scale]}})")
        lo, hi, n, scale = spec["from"], spec["to"], spec["steps"], spec.get("scale", "linear")
        for k, v in (("from", lo), ("to", hi)):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ConfigError(f"{where}.{k}: {v!r} is not allowed (allowed: a finite number)")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ConfigError(f"{where}.steps: {n!r} is not allowed (allowed: an integer >= 1)")
        if scale not in ("linear", "log"):
            raise ConfigError(f"{where}.scale: {scale!r} is not allowed (allowed: linear, log)")
        if n == 1:
            if lo != hi:
                _bad(f"{where}.steps", n, "2 or more when from != to")
            return (_tidy(lo),)
        if scale == "log":
            if lo <= 0 or hi <= 0:
                raise ConfigError(f"{where}.from: {lo!r} is not allowed (allowed: from, to > 0 with scale: log)")
            return tuple(_tidy(lo * (hi / lo) ** (k / (n - 1))) for k in range(n))
        return tuple(_tidy(lo + (hi - lo) * k / (n - 1)) for k in range(n))
    raise ConfigError(f"{where}: {spec!r} is not allowed (allowed: a list of values, or {{from, to, steps[, scale]}})")


def _bad(key: str, value: Any, allowed: str):
    raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {allowed})")


def _seeds(spec: Any) -> tuple[int, ...]:
    if isinstance(spec, int) and not isinstance(spec, bool):
        if spec < 1:
            _bad("seeds", spec, "an integer >= 1 (seeds 0..N-1), or a list of integers >= 0")
        return tuple(range(spec))
    if isinstance(spec, list) and spec and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in spec):
        if len(set(spec)) != len(spec):
            _bad("seeds", spec, "each seed once")
        return tuple(spec)
    _bad("seeds", spec, "an integer >= 1 (seeds 0..N-1), or a non-empty list of integers >= 0")


def _set(sc: Scenario, section: str, key: str, value: Any) -> Scenario:
    if key in ("seed", "preset", "core.preset"):
        raise ConfigError(f"{section}{key}: not allowed here (allowed: the seeds: key for seeds, preset: for the "
                          "preset)")
    try:
        return set_key(sc, key, _raw(value))
    except ConfigError as exc:
        raise ConfigError(f"{section}{exc}") from None


def _mapping(data: dict, key: str) -> dict:
    v = data.get(key) or {}
    if not isinstance(v, dict):
        _bad(key, v, "a mapping of keys to values")
    return v


def parse(data: dict, source: str = "study", where: Path | None = None, force: bool = False) -> Study:
    """A study from its mapping; every error is a ConfigError naming the key. A point whose
    observer gains fail their start-up check is refused as ``smofc sim`` refuses it,
    unless ``force``."""
    for k in data:
        if k in RENAMED:
            raise RenamedKey(k, RENAMED[k])
        if k not in KEYS:
            raise ConfigError(f"{k}: unknown key (allowed: {', '.join(KEYS)})")
    if "base" not in data:
        raise ConfigError(f"base: missing (allowed: {', '.join(BUILTIN)} or a scenario file)")
    base = data["base"]
    if not isinstance(base, str):
        _bad("base", base, f"{', '.join(BUILTIN)} or a scenario file")
    if base not in BUILTIN and where is not None and not Path(base).is_absolute() and (where / base).exists():
        base = str(where / base)  # a scenario file beside the study
    preset = data.get("preset", "robust")
    if preset not in PRESETS:
        _bad("preset", preset, ", ".join(PRESETS))
    try:
        sc = load_scenario(base, preset=preset)
    except ConfigError as exc:
        raise ConfigError(f"base: {exc}") from None
    duration = data.get("duration_s")
    if duration is not None:
        sc = _set(sc, "", "duration_s", duration)
    sets = tuple(_mapping(data, "set").items())
    for k, v in sets:
        sc = _set(sc, "set.", k, v)
    axes_spec = _mapping(data, "axes")
    axes = tuple(Axis(k, _axis_values(f"axes.{k}", v)) for k, v in axes_spec.items())
    for a in axes:
        if a.key in ("seed", "preset"):
            raise ConfigError(f"axes.{a.key}: not allowed (allowed: the seeds: key for seeds, preset: for the preset)")
    if sc.axes:
        # a multi-axis base: its axes are independent plants, each a run of its own; the
        # node is one more axis of the study, applied last (the others set the shared core)
        if any(a.key == "node" for a in axes):
            raise ConfigError("axes.node: not allowed (allowed: the base scenario's axes: list)")
        axes += (Axis("node", tuple(n for n, _one in sc.axis_scenarios())),)
    seeds = _seeds(data.get("seeds", 1))
    metrics = data.get("metrics", list(DEFAULT_METRICS))
    if not isinstance(metrics, list) or not metrics:
        _bad("metrics", metrics, "a non-empty list of " + ", ".join(METRIC_KEYS))
    for m in metrics:
        if m not in METRIC_KEYS:
            _bad("metrics", m, ", ".join(METRIC_KEYS))
    n_runs = math.prod(len(a.values) for a in axes) * len(seeds)
    if n_runs > MAX_RUNS:
        raise ConfigError(f"axes: {n_runs} runs is not allowed (allowed: at most {MAX_RUNS:,})")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        _bad("name", name, "a non-empty string")

    # every run built and checked now: a bad value of an axis stops the study before it starts
    runs: list[RunSpec] = []
    for vals in itertools.product(*(a.values for a in axes)):
        pt = sc
        node = 1
        for a, v in zip(axes, vals):
            if a.key == "node" and sc.axes:
                node, pt = v, dict(pt.axis_scenarios())[v]
            else:
                pt = _set(pt, "axes.", a.key, v)
        point = tuple((a.key, v) for a, v in zip(axes, vals))
        problems = [] if force else check_gains(pt.core.model, pt.core.observer)
        if problems:
            at = ", ".join(f"{k}={v}" for k, v in point) or "every run"
            raise ConfigError(f"axes: at {at}: {problems[0]} (use --force to run anyway)")
        for seed in seeds:
            run = dataclasses.replace(pt, seed=seed + 1000 * (node - 1))  # Scenario.axis_scenarios' seeds
            run.validate("")
            runs.append(RunSpec(len(runs), point, seed, run, run_digest(run)))
    return Study(name, source, base, preset, sc.duration_s, sets, axes, seeds, tuple(metrics), tuple(runs))


def load_study(path: str, force: bool = False) -> Study:
    """The study file at ``path``; a ConfigError says ``path: key: ...``."""
    data = load_yaml(path)
    try:
        return parse(data, path, Path(path).parent, force)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
