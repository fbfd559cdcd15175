"""Speed-sensor faults, applied to the measured speed inside the drive.

Paper Sec. II-B and eq. (3): w_meas = w + F. Kinds and their parameters (physical
units; the same table drives ``smofc inject --help``, the drive's validation and the
FAULT_INJECT framing):

=============  ==========================================================
abrupt         no parameter: the sensor disconnects and reads 0 rpm (the
               paper's worst case); ``offset`` (rpm): a persistent step
incipient      dF/dt = Sf F + U, F(0) = 0, i.e. F = U/Sf (e^(Sf tau) - 1)
intermittent   bursts of +``magnitude`` rpm; burst and gap lengths drawn
               from exponential laws of mean ``on``/``off`` s, ``seed``
drift          F = ``rate`` tau (rpm/s)
gain           reading scaled by ``g``
noise          extra white noise of ``rms`` rpm
stuck          the reading holds its value at the fault's start
clear          back to a healthy sensor
=============  ==========================================================

tau is the time since the fault's start. One fault is active at a time; a new
injection replaces the active one when its start time comes.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field


class FaultError(ValueError):
    """An injection request that names an unknown kind or a bad parameter."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    unit: str
    doc: str
    lo: float
    hi: float
    required: bool = True
    integer: bool = False
    lo_open: bool = False


@dataclass(frozen=True)
class KindSpec:
    code: int
    doc: str
    params: tuple[ParamSpec, ...] = ()


FAULT_KINDS: dict[str, KindSpec] = {
    "clear": KindSpec(0, "remove the active fault"),
    "abrupt": KindSpec(
        1,
        "sensor disconnect (reads 0 rpm), or a persistent step offset",
        (ParamSpec("offset", "rpm", "step offset; omit it for a disconnected sensor", -1e5, 1e5, required=False),),
    ),
    "incipient": KindSpec(
        2,
        "slowly growing offset, dF/dt = Sf F + U (paper eq. 3)",
        (
            ParamSpec("slope", "1/s", "Sf, the growth rate", 0.0, 20.0, lo_open=True),
            ParamSpec("u", "rpm/s", "U, the driving term", -1e4, 1e4),
        ),
    ),
    "intermittent": KindSpec(
        3,
        "fault-in/fault-out bursts of an offset",
        (
            ParamSpec("magnitude", "rpm", "offset during a burst", -1e5, 1e5),
            ParamSpec("on", "s", "mean burst length", 0.0, 1e4, lo_open=True),
            ParamSpec("off", "s", "mean gap length", 0.0, 1e4, lo_open=True),
            ParamSpec("seed", "", "seed of the burst times", 0, 2**24, integer=True, required=False),
        ),
    ),
    "drift": KindSpec(4, "offset ramping at a constant rate", (ParamSpec("rate", "rpm/s", "drift rate", -1e5, 1e5),)),
    "gain": KindSpec(5, "reading scaled by g", (ParamSpec("g", "", "gain (1 = healthy)", 0.0, 10.0),)),
    "noise": KindSpec(6, "extra white noise", (ParamSpec("rms", "rpm", "noise RMS", 0.0, 1e4),)),
    "stuck": KindSpec(7, "reading frozen at its value at the start"),
}
KIND_BY_CODE = {k.code: name for name, k in FAULT_KINDS.items()}


@dataclass(frozen=True)
class FaultSpec:
    """A validated fault: ``kind``, absolute ``start`` (plant time, s), ``params``."""

    kind: str
    start: float
    params: dict[str, float] = field(default_factory=dict)

    @property
    def code(self) -> int:
        return FAULT_KINDS[self.kind].code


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
        if k not in names:
            raise FaultError(f"{kind}.{k}: unknown parameter (allowed: {', '.join(names) or 'none'})")
    out: dict[str, float] = {}
    for p in spec.params:
        if p.name not in params or params[p.name] is None:
            if p.required:
                raise FaultError(f"{kind}.{p.name}: missing (allowed: {_range(p)})")
            continue
        v = params[p.name]
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise FaultError(f"{kind}.{p.name}: {v!r} is not a number (allowed: {_range(p)})") from None
        ok = math.isfinite(v) and (v > p.lo if p.lo_open else v >= p.lo) and v <= p.hi
        if ok and p.integer and v != int(v):
            ok = False
        if not ok:
            raise FaultError(f"{kind}.{p.name}: {v!r} is out of range (allowed: {_range(p)})")
        out[p.name] = v
    if not (math.isfinite(start) and start >= 0):
        raise FaultError(f"{kind}.at: {start!r} is out of range (allowed: a time >= 0 s)")
    return FaultSpec(kind, float(start), out)


def _range(p: ParamSpec) -> str:
    lo = "(" if p.lo_open else "["
    kind = "an integer" if p.integer else "a number"
    unit = f" {p.unit}" if p.unit else ""
    return f"{kind} in {lo}{p.lo:g}, {p.hi:g}]{unit}"


def incipient_offset(slope: float, u: float, tau: float) -> float:
    """F(tau) of eq. (3) with F(0) = 0, rpm."""
    if tau <= 0:
        return 0.0
    return u / slope * math.expm1(slope * tau)


class SensorFaultChannel:
    """The fault stage between the encoder's speed and ``speed_meas``."""

    def __init__(self, seed: int = 0):
        self._seed = seed
        self.active: FaultSpec | None = None
        self.pending: FaultSpec | None = None
        self._rng = random.Random(seed)
        self._held = 0.0
        self._burst_on = False
        self._next_toggle = 0.0
        self._burst_rng = random.Random(seed)

    def schedule(self, spec: FaultSpec) -> None:
        """Take ``spec`` effect at ``spec.start`` (replacing any fault still pending)."""
        self.pending = spec

    @property
    def kind_code(self) -> int:
        return self.active.code if self.active else 0

    def _activate(self, spec: FaultSpec, w_rpm: float) -> None:
        self.active = None if spec.kind == "clear" else spec
        self._held = w_rpm
        if spec.kind == "intermittent":
            self._burst_rng = random.Random(int(spec.params.get("seed", self._seed)))
            self._burst_on = True
            self._next_toggle = spec.start + self._burst_rng.expovariate(1.0 / spec.params["on"])

    def apply(self, t: float, w_rpm: float) -> float:
        """Measured speed at time ``t`` (s) for a healthy reading ``w_rpm``."""
        if self.pending is not None and t >= self.pending.start:
            spec, self.pending = self.pending, None
            self._activate(spec, w_rpm)
        f = self.active
        if f is None or t < f.start:
            return w_rpm
        k, p, tau = f.kind, f.params, t - f.start
        if k == "abrupt":
            return w_rpm + p["offset"] if "offset" in p else 0.0
        if k == "incipient":
            return w_rpm + incipient_offset(p["slope"], p["u"], tau)
        if k == "drift":
            return w_rpm + p["rate"] * tau
        if k == "gain":
            return w_rpm * p["g"]
        if k == "noise":
            return w_rpm + self._rng.gauss(0.0, p["rms"])
        if k == "stuck":
            return self._held
        if k == "intermittent":
            while t >= self._next_toggle:
                self._burst_on = not self._burst_on
                mean = p["on"] if self._burst_on else p["off"]
                self._next_toggle += self._burst_rng.expovariate(1.0 / mean)
            return w_rpm + p["magnitude"] if self._burst_on else w_rpm
        return w_rpm
