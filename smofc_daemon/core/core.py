"""The whole control core as one step function per sample.

Per sample k (the daemon's tick, the simulator's step), in this order:

1. observer: the current i_k and the voltage held over the last step give w_hat_k;
2. reference: w_ref(t_k), dw_ref(t_k);
3. detection: residual |w_meas - w_hat| against the threshold -> feedback mode;
4. feedback w_c = w_meas (SENSOR) or w_hat (ESTIMATED);
5. cascade output -> V_k (saturated).

:meth:`ControlCore.step` does 1-5 and returns the command; :meth:`ControlCore.update`
does the bookkeeping after the command has left (cascade integrals, RLS). Nothing here
reads a clock or a socket. All speeds inside are rad/s; rpm only at the edges.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

from smofc_daemon.core.config import CoreConfig
from smofc_daemon.core.controllers import make_cascade
from smofc_daemon.core.fdi import ESTIMATED, SENSOR, FaultDetector, FdiEvent
from smofc_daemon.core.observer import make_observer
from smofc_daemon.core.reference import Reference
from smofc_daemon.core.rls import ResistanceIdentifier
from smofc_daemon.core.thermal import WindingTemperature

from smofc_common.units import RPM_PER_RAD_S


def _signal(unit: str, doc: str) -> Any:
    return field(metadata={"record": True, "unit": unit, "doc": doc})


@dataclass
class CoreOutput:
    """One sample of the control core. The fields marked ``record``, in this order, are the
    per-tick record: :data:`RECORD` names them, and the simulator's signals and CSV, the
    telemetry ring and the Rerun stream take their columns from it (one edit adds one).
    Record units are the display units (rpm, A, V); the core computes in rad/s."""

    w_ref: float = _signal("rpm", "speed reference")
    w_meas: float = _signal("rpm", "measured speed")
    w_hat: float = _signal("rpm", "observer estimate")
    residual: float = _signal("rpm", "|w_meas - w_hat|, raw (the CUSUM evaluates it low-passed: fdi.residual_filter_s)")
    threshold: float = _signal("rpm", "detection threshold in force")
    mode: int = _signal("", "feedback mode: SENSOR, ESTIMATED (DBC value table CTRL_STATUS.mode)")
    i_ref: float = _signal("A", "current reference")
    i: float = _signal("A", "measured current")
    V: float = _signal("V", "voltage command")
    sigma_w: float = _signal("", "speed-loop sliding variable")
    sigma_i: float = _signal("", "current-loop sliding variable")
    R: float = _signal("ohm", "armature resistance in use (the observer's): identified, at the winding's temperature")
    T_winding: float = _signal("degC", "winding temperature of the thermal model (core.thermal; T_amb without it)")
    event: FdiEvent | None = None
    finite: bool = True


#: the per-tick record's fields, in order
RECORD: tuple[str, ...] = tuple(f.name for f in fields(CoreOutput) if f.metadata.get("record"))
#: the record's units by field
RECORD_UNITS: dict[str, str] = {f.name: f.metadata["unit"] for f in fields(CoreOutput) if f.metadata.get("record")}
#: ``record(out)``: the record's values of a CoreOutput, in RECORD order (one C call)
record = operator.attrgetter(*RECORD)


class CoreInterface(Protocol):
    """What the node (smofc_daemon/daemon/node.py) and the simulator (smofc/sim/lockstep.py)
    ask of a core, and all they ask: ControlCore, and the commissioning's sequence behind
    the same node (identify/experiments.py), implement it."""

    reference: Reference | None  #: the speed reference in use (a restart rejoins it)

    def step(self, t: float, w_meas: float, i_meas: float, command_delay: float | None = None,
             periods: int = 1) -> CoreOutput:
        """One sample (rad/s, A at t s) -> the command."""

    def update(self) -> None:
        """Bookkeeping after the command of step() has left."""

    def missing_sample_voltage(self, last_v: float) -> float:
        """The command of a tick without samples, V."""

    def set_reference(self, reference: Reference) -> None: ...

    def restart(self, i: float, w: float, on_estimate: bool = False) -> None:
        """Start from a measured state: current ``i`` (A), speed ``w`` (rad/s);
        ``on_estimate``: the feedback starts on the estimate (a detection not cleared)."""

    def take_winding(self, old: "CoreInterface", t: float) -> None:
        """A restart at ``t`` s after ``old`` stopped: the winding keeps its heat."""

    def clear(self, t: float) -> tuple[FdiEvent | None, str]:
        """An operator clear: (the event, '') or (None, why not)."""

    @property
    def mode(self) -> int:
        """The feedback in use: SENSOR or ESTIMATED (core/fdi.py)."""

    @property
    def w_hat(self) -> float:
        """The speed estimate, rad/s."""

    @property
    def R_identified(self) -> float | None:
        """The resistance the online identification holds, ohm (None: none runs)."""


class ControlCore:
    def __init__(self, cfg: CoreConfig):
        self.cfg = cfg
        h = cfg.period_s
        self.h = h
        self.observer = make_observer(cfg.model, cfg.observer, h)
        self.fdi = FaultDetector(cfg.fdi)
        self.cascade = make_cascade(cfg.model, cfg.controller, h)
        self.reference = Reference(cfg.reference)
        self.rls = ResistanceIdentifier(cfg.model, cfg.rls, h) if cfg.rls.enabled else None
        self.thermal = WindingTemperature(cfg.thermal) if cfg.thermal.enabled else None
        self._R_applied = cfg.model.R  #: the R the observer was last discretised with, ohm
        self._h_step = h  #: the last step's length (periods x h), s
        self.t_last = 0.0  #: the time of the last step, s
        if self.thermal is not None and self.thermal.factor != 1.0:  # a winding not at T_amb at start
            self._set_temperature()
        self.v_held = 0.0  #: the last command, V (applies from command_delay into the step)
        self.v_before = 0.0  #: the command before it, V (holds for command_delay)
        self.tick = 0
        self.residual_filtered = 0.0  #: rpm, for the RLS freeze
        self._commissioning = cfg.rls.enabled  #: until the first step says otherwise
        self._last: CoreOutput | None = None
        self._rpm_per_a = cfg.model.R / cfg.model.Kb * RPM_PER_RAD_S  #: the fixed model's R / Kb, rpm/A

    def set_reference(self, reference: Reference) -> None:
        self.reference = reference

    def restart(self, i: float, w: float, on_estimate: bool = False) -> None:
        """Start from a measured state (CoreInterface.restart): the observer at ``i`` A and
        ``w`` rad/s."""
        if on_estimate:
            self.fdi.mode = ESTIMATED
        self.observer.reset(i, w)

    @property
    def mode(self) -> int:
        return self.fdi.mode

    @property
    def w_hat(self) -> float:
        return self.observer.w_hat

    @property
    def R_identified(self) -> float | None:
        return self.rls.R if self.rls is not None else None

    @property
    def events(self) -> list[FdiEvent]:
        """The detector's events so far (detections, re-admissions, clears)."""
        return self.fdi.events

    @property
    def electrical_identified(self) -> tuple[float, float] | None:
        """(R ohm, Kb V s/rad) the online identification holds (None: none runs)."""
        return (self.rls.R, self.rls.Kb) if self.rls is not None else None

    def step(self, t: float, w_meas: float, i_meas: float, command_delay: float | None = None,
             periods: int = 1) -> CoreOutput:
        """One sample: ``w_meas`` rad/s and ``i_meas`` A at time ``t`` s -> the command.
        ``command_delay`` (s): how long after its sample the last command reached the
        drive, if the caller measured it (the daemon does); else ``model.command_delay_s``."""
        # ``periods`` > 1: samples were missed and this one closes that many periods (the
        # last command held throughout). The observer crosses them a period at a time, this
        # sample's current standing in for the missing ones: one step over the whole gap
        # leaves the discrete observer's stable range (a 1 s gap at a 50 ms period gave a
        # 3,000 rpm transient and a false detection on a healthy sensor).
        self._h_step = self.h * max(periods, 1)
        self.t_last = t
        obs = self.observer
        obs.set_step(self.h)
        if command_delay is not None:
            obs.set_delay(command_delay)
        w_hat = obs.update(i_meas, self.v_held, self.v_before)
        for _ in range(periods - 1):
            w_hat = obs.update(i_meas, self.v_held, self.v_held)
        w_ref, dw_ref = self.reference(t)
        commissioning = self.rls is not None and t < self.cfg.rls.commissioning_s
        if self._commissioning and not commissioning and self.rls is not None:
            self.rls.end_commissioning()
        self._commissioning = commissioning
        rls = self.rls
        # the estimate's error the in-use model's lag behind the identified one explains
        if rls is None:
            gap, rpm_per_a = 0.0, self._rpm_per_a
        else:
            # signed, at this operating point: along the direction the data has not split
            # (one speed and current held) R_ls and Kb_ls move far apart and cancel here
            gap = abs((rls.Kb - rls.Kb_ls) * w_meas + (rls.R - rls.R_ls) * i_meas) / rls.Kb
            rpm_per_a = rls.R / rls.Kb * RPM_PER_RAD_S
        ev = self.fdi.update(self.tick, t, self.h, w_meas * RPM_PER_RAD_S, w_hat * RPM_PER_RAD_S,
                             w_ref * RPM_PER_RAD_S, inhibit=self._commissioning, s_obs=self.observer.s,
                             i_meas=i_meas, model_gap_rpm=gap * RPM_PER_RAD_S, rpm_per_a=rpm_per_a)
        mode = self.fdi.mode
        w_c = w_meas if mode == SENSOR else w_hat
        v = self.cascade.output(w_ref, dw_ref, w_c, i_meas)
        c = self.cascade
        finite = all(math.isfinite(x) for x in (v, w_hat, c.i_ref, c.sigma_w, c.sigma_i))
        r = RPM_PER_RAD_S
        th = self.thermal
        out = CoreOutput(w_ref * r, w_meas * r, w_hat * r, self.fdi.residual_rpm, self.fdi.threshold_rpm, mode, c.i_ref,
                         i_meas, v if finite else 0.0, c.sigma_w, c.sigma_i, self._R_applied,
                         th.T if th is not None else self.cfg.thermal.T_amb, ev, finite)
        self._last = out
        self._w_meas = w_meas
        return out

    def missing_sample_voltage(self, last_v: float) -> float:
        """The command of a tick whose samples did not come (the daemon, before its
        missing_limit stops the loop): the last one held, V."""
        return last_v

    def update(self) -> None:
        """Bookkeeping after the command of :meth:`step` has been sent."""
        out = self._last
        if out is None:
            return
        self.cascade.update()
        th = self.thermal
        if th is not None:
            # the heat of this step through the resistance in use; no speed term (thermal.py)
            th.update(out.i, self._R_applied, self._h_step)
            if self.rls is not None:
                self.rls.set_temperature_factor(th.factor)
        moved = False
        if self.rls is not None:
            cfg = self.cfg
            # Freeze on the filtered residual: single noise peaks must not stop learning,
            # a growing fault must.
            a = self.h / (cfg.rls.freeze_filter_s + self.h)
            self.residual_filtered += a * (out.residual - self.residual_filtered)
            # ... and while the detector sees any evidence of a fault (the CUSUM charging):
            # a slow fault learnt into R or Kb would both hide in the estimate and widen
            # the adaptive threshold through the model gap
            trusted = out.mode == SENSOR and (self._commissioning or (
                self.residual_filtered < cfg.rls.freeze_fraction * out.threshold and not self.fdi.evidence))
            d = min(cfg.model.command_delay_s, self.h) / self.h
            v_avg = d * self.v_before + (1.0 - d) * self.v_held
            moved = self.rls.update(out.i, v_avg, self._w_meas, trusted)
        if moved or th is not None:
            self._apply_electrical(moved)
        self.v_before, self.v_held = self.v_held, out.V
        self.tick += 1

    def _apply_electrical(self, moved: bool = True) -> None:
        """The observer on the in-use R (identified and/or at the winding's temperature):
        re-discretised when the identifier moved or R changed by more than 1e-5 of itself
        (its bias then, dR i / Kb, is under 1e-3 rad/s at 4 A: not worth four exp() a tick)."""
        rls = self.rls
        if rls is not None:
            R, Kb = rls.R, rls.Kb
        else:
            # the winding's temperature moves R (this is reached with a thermal model only)
            factor = self.thermal.factor if self.thermal is not None else 1.0
            R, Kb = self.cfg.model.R * factor, self.cfg.model.Kb
        if moved or abs(R - self._R_applied) > 1e-5 * self._R_applied:
            self.observer.set_electrical(R, Kb)
            self._R_applied = R

    def _set_temperature(self) -> None:
        """The thermal model's temperature changed outside a step: R in use follows it."""
        if self.rls is not None and self.thermal is not None:
            self.rls.set_temperature_factor(self.thermal.factor)
        self._apply_electrical()

    def take_winding(self, old: "ControlCore", t: float) -> None:
        """A restart at ``t`` (s) after ``old`` stopped: the winding keeps its heat, less
        what it lost at 0 V since old's last step."""
        if self.thermal is not None and old.thermal is not None:
            self.thermal.T = old.thermal.T
            self.thermal.cool(t - old.t_last)
            self._set_temperature()

    def clear(self, t: float) -> tuple[FdiEvent | None, str]:
        """An operator clear at ``t`` (s): the feedback back to the sensor, a latched
        detection included, if the residual allows it; (the event, '') or (None, why not)."""
        why = self.fdi.clear_refusal()
        if why:
            return None, why
        return self.fdi.clear(self.tick, t), ""


__all__ = ["ControlCore", "CoreInterface", "CoreOutput", "RECORD", "RECORD_UNITS", "record", "SENSOR", "ESTIMATED"]
