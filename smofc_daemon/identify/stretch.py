"""The fault-free closed-loop stretch at the end of commissioning: the control core on
the identified model (the same ControlCore as ``smofc run``), its residual recorded once
the online identification's commissioning window and the ramp are over."""

from __future__ import annotations

import dataclasses

import numpy as np

from smofc_common.units import RPM_PER_RAD_S
from smofc_daemon.core.core import ControlCore, CoreOutput
from smofc_daemon.identify.analysis import Identified
from smofc_daemon.identify.limits import Limits

#: after the RLS commissioning window, this long for the ramp's transient to pass, s
SETTLE_S = 1.0


def model_of(cfg_model, m: Identified, limits: Limits):
    """The core's model with the identified parameters, current and voltage within the limits."""
    return dataclasses.replace(cfg_model, R=m.R.value, L=m.L.value, Kt=m.Kt.value, Kb=m.Kb.value, J=m.J.value,
                               B=m.B.value, Tc=m.Tc.value,
                               max_current_a=min(cfg_model.max_current_a, 0.9 * limits.max_current),
                               max_voltage_v=min(cfg_model.max_voltage_v, limits.max_voltage))


def stretch_config(cfg, m: Identified, obs: dict, pi: dict, limits: Limits, w_rad_s: float, duration: float):
    """The daemon config of the stretch: identified model, derived gains, a ramp to
    ``w_rad_s`` and hold; ``duration`` s."""
    c = cfg.core
    core = dataclasses.replace(
        c, model=model_of(c.model, m, limits),
        observer=dataclasses.replace(c.observer, k1=obs["k1"], k2=obs["k2"],
                                     max_unmodelled_accel=obs["max_unmodelled_accel"]),
        controller=dataclasses.replace(c.controller, pi=dataclasses.replace(c.controller.pi, **pi)),
        reference=dataclasses.replace(c.reference, profile="ramp_hold", speed_rpm=round(w_rad_s * RPM_PER_RAD_S, 1),
                                      start_s=0.0, ramp_s=1.0))
    return dataclasses.replace(cfg, core=core), duration


class StretchCore(ControlCore):
    """The control core, recording its residual; ends (0 V) after ``duration`` s or at a limit."""

    def __init__(self, cfg, limits: Limits, duration: float):
        super().__init__(cfg)
        self.limits, self.duration = limits, duration
        self.failed: str | None = None
        self.finished = False
        self._e: list[float] = []
        self._e_f: list[float] = []
        self._from = cfg.rls.commissioning_s + SETTLE_S

    def step(self, t: float, w_meas: float, i_meas: float, command_delay: float | None = None,
             periods: int = 1) -> CoreOutput:
        out = super().step(t, w_meas, i_meas, command_delay, periods)
        lim = self.limits
        if abs(i_meas) > lim.max_current:
            self.failed = (
                self.failed or f"the current reached {i_meas:+.3f} A, beyond --max-current {lim.max_current:g} A"
            )
        elif abs(out.w_meas) > lim.max_speed_rpm:
            self.failed = self.failed or (f"the speed reached {out.w_meas:+.0f} rpm, beyond --max-speed "
                                          f"{lim.max_speed_rpm:g} rpm")
        if t >= self._from and periods == 1 and not self.finished:
            self._e.append(out.w_meas - out.w_hat)
            self._e_f.append(self.fdi.e_f)
        if t >= self.duration:
            self.finished = True
        if self.failed or self.finished:
            out = dataclasses.replace(out, V=0.0)
        return out

    def e_rpm(self) -> np.ndarray:
        return np.asarray(self._e)

    def e_f_rpm(self) -> np.ndarray:
        return np.asarray(self._e_f)
