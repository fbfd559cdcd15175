"""Speed-sensor faults, applied to the measured speed inside the drive.

Paper Sec. II-B and eq. (3): w_meas = w + F. The kinds, their parameters (physical
units) and what each does are the rows of :data:`FAULT_KINDS`; the same table drives
``smofc inject --help``, the drive's validation, the FAULT_INJECT framing and the
simulator's ``fault:`` section. One fault is active at a time; a new injection
replaces the active one when its start time comes.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

from smofc_common.config import BOUNDS, describe_bounds, out_of_bounds


class FaultError(ValueError):
    """An injection request that names an unknown kind or a bad parameter."""


@dataclass(frozen=True)
class ParamSpec:
    """A fault's parameter; its bounds in the config's vocabulary (``min``/``gt`` <= v, v <
    ``lt``/<= ``max``: smofc_common.config.BOUNDS)."""

    name: str
    unit: str
    doc: str
    min: float | None = None
    max: float | None = None
    gt: float | None = None
    lt: float | None = None
    required: bool = True
    integer: bool = False
    #: what ``smofc sim`` uses when a scenario leaves the parameter out (None: nothing)
    default: float | None = None

    @property
    def bounds(self) -> dict[str, float]:
        return {k: v for k in BOUNDS if (v := getattr(self, k)) is not None}

    def allowed(self) -> str:
        """What the parameter allows, as the config's errors say it."""
        return describe_bounds(self.bounds, "integer" if self.integer else "number", self.unit or None)


@dataclass(frozen=True)
class FaultSpec:
    """A validated fault: ``kind``, absolute ``start`` (plant time, s), ``params``."""

    kind: str
    start: float
    params: dict[str, float] = field(default_factory=dict)

    @property
    def code(self) -> int:
        return FAULT_CODES[self.kind]


class Context(NamedTuple):
    """What an activation may use: the channel's noise stream and seed, and the healthy
    reading at the fault's start (rpm)."""

    rng: random.Random
    seed: int
    w0: float


#: ``reading(t, w_rpm) -> rpm``: the faulty reading at plant time t (s) for the healthy
#: one; built once per activation by a kind's ``make(spec, context)``.
Reading = Callable[[float, float], float]


def _abrupt(f: FaultSpec, ctx: Context) -> Reading:
    if "magnitude_rpm" not in f.params:
        return lambda t, w: 0.0
    m = f.params["magnitude_rpm"]
    return lambda t, w: w + m


def _incipient(f: FaultSpec, ctx: Context) -> Reading:
    s, u, t0 = f.params["slope"], f.params["u"], f.start
    return lambda t, w: w + incipient_offset(s, u, t - t0)


class _Bursts:
    """Intermittent: +magnitude during bursts; burst and gap lengths exponential."""

    def __init__(self, f: FaultSpec, ctx: Context):
        self.m, self.on, self.off = f.params["magnitude_rpm"], f.params["on_s"], f.params["off_s"]
        self.rng = random.Random(int(f.params.get("seed", ctx.seed)))
        self.burst = True
        self.next_toggle = f.start + self.rng.expovariate(1.0 / self.on)

    def __call__(self, t: float, w: float) -> float:
        while t >= self.next_toggle:
            self.burst = not self.burst
            self.next_toggle += self.rng.expovariate(1.0 / (self.on if self.burst else self.off))
        return w + self.m if self.burst else w


def _drift(f: FaultSpec, ctx: Context) -> Reading:
    r, t0 = f.params["rate_rpm_s"], f.start
    return lambda t, w: w + r * (t - t0)


def _gain(f: FaultSpec, ctx: Context) -> Reading:
    g = f.params["g"]
    return lambda t, w: w * g


def _noise(f: FaultSpec, ctx: Context) -> Reading:
    rms, gauss = f.params["rms_rpm"], ctx.rng.gauss
    return lambda t, w: w + gauss(0.0, rms)


def _stuck(f: FaultSpec, ctx: Context) -> Reading:
    w0 = ctx.w0
    return lambda t, w: w0


@dataclass(frozen=True)
class KindSpec:
    """One row of the fault table: what the kind does (``make``), its parameters in the
    order FAULT_INJECT carries them, and its help text. The wire code is the DBC's."""

    doc: str
    make: Callable[[FaultSpec, Context], Reading] | None
    params: tuple[ParamSpec, ...] = ()


#: old parameter names and their new ones (a time, speed or rate ends in its unit; the
#: paper's Sf and U keep theirs): refused naming the new one
RENAMED_PARAMS = {"magnitude": "magnitude_rpm", "on": "on_s", "off": "off_s", "rate": "rate_rpm_s", "rms": "rms_rpm"}

#: The fault table. A new kind is one row here and one value in the DBC's
#: FAULT_INJECT.kind and DRIVE_HEARTBEAT.fault_kind tables; the drive, ``smofc inject`` and
#: ``smofc sim`` take it from here (tests/test_faults_protocol.py builds a throw-away one).
FAULT_KINDS: dict[str, KindSpec] = {
    "clear": KindSpec("remove the active fault", None),
    "abrupt": KindSpec(
        "sensor disconnect (reads 0 rpm, the paper's worst case), or a persistent step of +magnitude_rpm",
        _abrupt,
        (ParamSpec("magnitude_rpm", "rpm", "step offset; omit it for a disconnected sensor", min=-1e5, max=1e5,
                            required=False),),
    ),
    "incipient": KindSpec(
        "slowly growing offset, dF/dt = Sf F + U, F(0) = 0: F = U/Sf (e^(Sf tau) - 1) (paper eq. 3)",
        _incipient,
        (
            ParamSpec("slope", "1/s", "Sf, the growth rate", gt=0.0, max=20.0, default=0.3),
            # U = 1 rpm/s calibrates the paper's lost U: the ideal-observer delay
            # ln(1 + thr Sf/U)/Sf is then 4.08 s at Sf = 0.3, thr = 8 rpm (paper: 4.2 s).
            ParamSpec("u", "rpm/s", "U, the driving term", min=-1e4, max=1e4, default=1.0),
        ),
    ),
    "intermittent": KindSpec(
        "bursts of +magnitude_rpm; burst and gap lengths exponential of mean on_s / off_s",
        _Bursts,
        (
            ParamSpec("magnitude_rpm", "rpm", "offset during a burst", min=-1e5, max=1e5, default=30.0),
            ParamSpec("on_s", "s", "mean burst length", gt=0.0, max=1e4, default=0.3),
            ParamSpec("off_s", "s", "mean gap length", gt=0.0, max=1e4, default=1.0),
            ParamSpec("seed", "", "seed of the burst times (omitted: the drive's)", min=0, max=2**24, integer=True,
                      required=False, default=0),
        ),
    ),
    "drift": KindSpec("F = rate_rpm_s tau", _drift,
                      (ParamSpec("rate_rpm_s", "rpm/s", "drift rate", min=-1e5, max=1e5, default=10.0),)),
    "gain": KindSpec("reading times g", _gain,
                     (ParamSpec("g", "", "gain (1 = healthy)", min=0.0, max=10.0, default=0.5),)),
    "noise": KindSpec(
        "extra white noise of rms_rpm", _noise,
        (ParamSpec("rms_rpm", "rpm", "noise RMS", min=0.0, max=1e4, default=5.0),)
    ),
    "stuck": KindSpec("reading frozen at its value at the start", _stuck),
}


def _wire_codes() -> dict[str, int]:
    """FAULT_INJECT.kind's value table (the DBC is the one place of the codes); every
    row of the table must have a code and DRIVE_HEARTBEAT.fault_kind must name the same ones."""
    from smofc_protocol.protocol import choice_names

    inject = choice_names("FAULT_INJECT", "kind")
    diag = choice_names("DRIVE_HEARTBEAT", "fault_kind")
    codes = {n: c for c, n in enumerate(inject)}
    missing = [k for k in FAULT_KINDS if k not in codes]
    if missing or set(inject) != set(FAULT_KINDS) or diag[1:] != inject[1:]:
        raise RuntimeError(f"fault table {list(FAULT_KINDS)} and the DBC's FAULT_INJECT.kind {list(inject)} / "
                           f"DRIVE_HEARTBEAT.fault_kind {list(diag)} disagree")
    return codes


#: kind -> wire code, and back
FAULT_CODES = _wire_codes()
KIND_BY_CODE = {c: n for n, c in FAULT_CODES.items()}


def defaults(kind: str) -> dict[str, float]:
    """The kind's parameter defaults (what a scenario that leaves them out runs with)."""
    return {p.name: p.default for p in FAULT_KINDS[kind].params if p.default is not None}


def make_fault(kind: str, params: dict[str, float] | list[float], start: float = 0.0) -> FaultSpec:
    """Validate and build a :class:`FaultSpec`; raise :class:`FaultError` with one line."""
    if kind not in FAULT_KINDS:
        raise FaultError(f"kind: {kind!r} is not a fault kind (allowed: {', '.join(FAULT_KINDS)})")
    spec = FAULT_KINDS[kind]
    if not isinstance(params, dict):
        if len(params) > len(spec.params):
            raise FaultError(f"{kind}: {len(params)} parameters given, at most {len(spec.params)} allowed")
        params = {p.name: v for p, v in zip(spec.params, params)}
    names = {p.name for p in spec.params}
    for k in params:
        if k in RENAMED_PARAMS and RENAMED_PARAMS[k] in names:
            raise FaultError(f"{kind}.{k}: renamed (allowed: {RENAMED_PARAMS[k]}, the same value)")
        if k not in names:
            raise FaultError(f"{kind}.{k}: unknown parameter (allowed: {', '.join(names) or 'none'})")
    out: dict[str, float] = {}
    for p in spec.params:
        if p.name not in params or params[p.name] is None:
            if p.required:
                raise FaultError(f"{kind}.{p.name}: missing (allowed: {p.allowed()})")
            continue
        v = params[p.name]
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise FaultError(f"{kind}.{p.name}: {v!r} is not a number (allowed: {p.allowed()})") from None
        ok = math.isfinite(v) and not out_of_bounds(v, p.bounds)
        if ok and p.integer and v != int(v):
            ok = False
        if not ok:
            raise FaultError(f"{kind}.{p.name}: {v!r} is out of range (allowed: {p.allowed()})")
        out[p.name] = v
    if not (math.isfinite(start) and start >= 0):
        raise FaultError(f"{kind}.at: {start!r} is out of range (allowed: a time >= 0 s)")
    return FaultSpec(kind, float(start), out)


def incipient_offset(slope: float, u: float, tau: float) -> float:
    """F(tau) of eq. (3) with F(0) = 0, rpm."""
    if tau <= 0:
        return 0.0
    return u / slope * math.expm1(slope * tau)


class SensorFaultChannel:
    """The fault stage between the encoder's speed and ``speed_meas``."""

    def __init__(self, seed: int = 0):
        self.active: FaultSpec | None = None
        self.pending: FaultSpec | None = None
        self._seed = seed
        self._rng = random.Random(seed)  #: the noise kind's draws, one stream a run
        self._reading: Reading | None = None

    def schedule(self, spec: FaultSpec) -> None:
        """Take ``spec`` effect at ``spec.start`` (replacing any fault still pending)."""
        self.pending = spec

    @property
    def kind_code(self) -> int:
        return self.active.code if self.active else 0

    def apply(self, t: float, w_rpm: float) -> float:
        """Measured speed at time ``t`` (s) for a healthy reading ``w_rpm``."""
        if self.pending is not None and t >= self.pending.start:
            spec, self.pending = self.pending, None
            make = FAULT_KINDS[spec.kind].make
            self.active = spec if make is not None else None
            self._reading = make(spec, Context(self._rng, self._seed, w_rpm)) if make is not None else None
        if self._reading is None:
            return w_rpm
        return self._reading(t, w_rpm)
