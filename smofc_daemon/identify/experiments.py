"""The commissioning experiments as one step function per sample.

:class:`Experiments` has the control core's interface (``step`` -> CoreOutput,
``update``), so the daemon's real-time shell and node run it unchanged: SYNC, the
samples, supervision, the command held on a lost sample and SAFE_STOP all stay theirs.
Inside, a generator plays the sequence, one command per sample:

1. **R**, at standstill: a PI current loop holds +-1/3, 2/3, 1 of ``i_R`` (below
   break-away; halved and retried if the rotor moves), V = R i + V0 over the holds.
2. **L**, at standstill: a square wave of voltage; tau = L/R from the current's steps
   (an output-error fit with the measured command latencies, after the run).
3. **Kb, B, Tc, J**: steady speeds at 1/4 .. 4/4 of the top speed in each direction
   (open-loop voltage, every command passed through a current governor); Kb = Kt from
   V - R i = Kb w, B and Tc from Kt i = B w + Tc sign w, J from the transients between
   levels.

Every command is clipped to the voltage limit and by the governor to what keeps the
current within ``0.9 max_current`` (the back-emf measured from the last step); a sample
beyond a limit ends the run (0 V, exit 1) with the reason in :attr:`failed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from smofc_common.units import RAD_S_PER_RPM, RPM_PER_RAD_S
from smofc_daemon.core.config import CoreConfig
from smofc_daemon.core.core import CoreOutput
from smofc_daemon.core.fdi import SENSOR
from smofc_daemon.identify import fit
from smofc_daemon.identify.analysis import l_segment_clean, r_holds
from smofc_daemon.identify.limits import Limits


#: the L phase: square-wave halves free of lost samples it plays for, and its most cycles
L_HALVES, L_CYCLES = 12, 40


class IdentificationError(Exception):
    """The run cannot identify the motor (the reason is the message; exit 1)."""


@dataclass
class Recording:
    """One row a sample: what came in and the command that went out (SI units)."""

    t: list = field(default_factory=list)  #: s since the first sample
    w: list = field(default_factory=list)  #: measured speed, rad/s
    i: list = field(default_factory=list)  #: measured current, A
    v: list = field(default_factory=list)  #: the command sent on this sample, V
    d: list = field(default_factory=list)  #: latency of the previous sample's command, s (nan: not measured)
    tag: list = field(default_factory=list)  #: what the sample belongs to (see Experiments)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "w", "i", "v", "d")} | {"tag": np.asarray(self.tag)}


class Experiments:
    """The identification sequence behind the control core's interface
    (core.CoreInterface): the node runs it as it runs a ControlCore."""

    reference = None
    mode = SENSOR  #: the measured speed is what it records; no detector runs
    w_hat = 0.0
    R_identified = None

    def __init__(self, core: CoreConfig, limits: Limits, progress=None):
        self.cfg = core
        self.h = core.period_s
        self.limits = limits
        self.progress = progress or (lambda msg: None)
        self.model = core.model  #: the configured model: first guesses only
        self.rec = Recording()
        self.finished = False
        self.failed: str | None = None
        self.i_R = 0.0  #: the standstill current used, A
        self.R: fit.Estimate | None = None
        self.V0 = 0.0
        self.Kb_guess: float | None = None
        self._t0: float | None = None
        self._gen = self._sequence()
        self._sample = None
        next(self._gen)
        self._tag = "start"

    # ------------------------------------------------------------ interface
    def set_reference(self, reference) -> None:
        pass  # a SPEED_REF during commissioning is ignored

    def restart(self, i: float, w: float, on_estimate: bool = False) -> None:
        pass  # the sequence starts from whatever the motor does

    def take_winding(self, old, t: float) -> None:
        pass  # no restart here (the node's restart asks it of a core)

    def clear(self, t: float):
        return None, "commissioning runs no detector"

    def step(self, t: float, w_meas: float, i_meas: float, command_delay: float | None = None,
             periods: int = 1) -> CoreOutput:
        if self._t0 is None:
            self._t0 = t
        lim = self.limits
        if self.failed is None and not self.finished:
            if abs(i_meas) > lim.max_current:
                self.failed = f"the current reached {i_meas:+.3f} A, beyond --max-current {lim.max_current:g} A"
            elif abs(w_meas) * RPM_PER_RAD_S > lim.max_speed_rpm:
                self.failed = (f"the speed reached {w_meas * RPM_PER_RAD_S:+.0f} rpm, beyond --max-speed "
                               f"{lim.max_speed_rpm:g} rpm")
        v = 0.0
        if self.failed is None and not self.finished:
            # periods > 1: samples were lost; the command was held on them, the fits skip them
            self._sample = (t - self._t0, w_meas, i_meas, periods)
            try:
                v = self._gen.send(self._sample)
            except StopIteration:
                self.finished = True
                v = 0.0
            except IdentificationError as exc:
                self.failed = str(exc)
                v = 0.0
        v = max(-lim.max_voltage, min(lim.max_voltage, round(v, 3)))  # the wire's 1 mV: record what is sent
        r = self.rec
        r.t.append(t - self._t0)
        r.w.append(w_meas)
        r.i.append(i_meas)
        r.v.append(v)
        r.d.append(math.nan if command_delay is None else command_delay)
        if periods != 1:
            r.tag.append("lost")  # the first sample after a gap: the fits at a fixed step skip it
        else:
            r.tag.append(self._tag)
        w_rpm = w_meas * RPM_PER_RAD_S
        return CoreOutput(0.0, w_rpm, w_rpm, 0.0, 0.0, SENSOR, 0.0, i_meas, v, 0.0, 0.0, self.model.R,
                          self.cfg.thermal.T_amb, None, True)

    def update(self) -> None:
        pass

    def missing_sample_voltage(self, last_v: float) -> float:
        """A tick without its samples: the last command held, as the control core does,
        within what the governor allows from the last samples (V). The sequence is open
        loop on the levels, so a held command is the one the plan wanted: the tick is
        tagged ``lost`` and the fits do without its row, nothing after it is disturbed.
        (0 V here braked the rotor at speed: every lost tick spoiled 50 ms, and on a
        VM that loses a sample in 30 ms the transients could not be fitted.)"""
        if self.failed is not None or self.finished or not self.rec.w:
            return 0.0
        return round(self._governed(last_v, self.rec.w[-1], self.rec.i[-1]), 3)

    # ------------------------------------------------------------- helpers
    def _governed(self, v_target: float, w: float, i: float) -> float:
        """``v_target`` limited so the current heads for no more than 0.9 max_current:
        V - e = R i_inf with e the back-emf the last step measured. The last step is as
        long as the ticks it spans: after lost samples L di/dt over one period would be
        that many times too large, and a falling current would let the command drive it
        past the limit (tests/test_identify_lost_samples.py)."""
        R = self.R.value if self.R is not None else self.model.R
        r = self.rec
        if len(r.v) >= 2:
            periods = self._sample[3] if self._sample is not None else 1
            e = r.v[-1] - self.V0 - R * i - self.model.L * (i - r.i[-1]) / (periods * self.h)
        else:
            e = 0.0
        i_lim = 0.9 * self.limits.max_current
        lo, hi = e - R * i_lim, e + R * i_lim
        return max(lo, min(hi, v_target))

    def _hold_current(self, target: float, duration: float, tag: str):
        """A PI current loop at standstill to ``target`` A for ``duration`` s (R, L from the
        configured model: a +-30 % error only changes the loop's bandwidth a little)."""
        m, h = self.model, self.h
        wc = 60.0  #: rad/s: slow against L/R, fast against the hold
        kp, ki = wc * m.L, wc * m.R
        integ = self.rec.v[-1] if self.rec.v else 0.0
        self._tag = tag
        for _ in range(int(round(duration / h))):
            e = target - self._sample[2]
            yield self._governed(integ + kp * e, self._sample[1], self._sample[2])
            integ += ki * h * e

    def _moved_since(self, since: int) -> bool:
        """The rotor turned since sample ``since``: any speed beyond the encoder's
        resolution (2 pi / (cpr h) per count, 0.08 rad/s at 40,000 counts) or an angle."""
        w = np.asarray(self.rec.w[since:])
        return bool(np.any(np.abs(w) > 1.0) or abs(float(np.sum(w)) * self.h) > 0.01)

    # ------------------------------------------------------------ sequence
    def _sequence(self):
        yield  # primed; the first send() is the first sample
        yield from self._phase_r()
        yield from self._phase_l()
        yield from self._phase_speed()
        self._tag = "done"
        for _ in range(int(0.1 / self.h)):
            yield 0.0

    def _phase_r(self):
        lim = self.limits
        # Below break-away (static friction / Kt, less the belt's ripple torque): 0.15 A
        # turns no motor of the +-30 % family of ours; the rotor is watched and the
        # current halved if it moves anyway.
        self.i_R = min(0.15, 0.5 * lim.max_current)
        if self.i_R < 0.04:
            raise IdentificationError(f"--max-current {lim.max_current:g} A is too low: the R holds need 0.04 A "
                                      "(8x the current noise) at a limit of twice that")
        for _attempt in range(4):
            self.progress(f"R: standstill current holds at +-{self.i_R * 1e3:.0f} mA")
            start = len(self.rec.t)
            levels = [f * self.i_R for f in (1 / 3, 2 / 3, 1.0, -1 / 3, -2 / 3, -1.0)]
            for k, lvl in enumerate(levels):
                yield from self._hold_current(lvl, 0.45, f"R{k}")
            yield from self._hold_current(0.0, 0.1, "R-end")
            if not self._moved_since(start):
                break
            self.rec.tag[start:] = ["R-moved"] * (len(self.rec.tag) - start)  # not for the fit
            self.i_R *= 0.5
            if self.i_R < 0.02:
                raise IdentificationError("the rotor turns at 20 mA: cannot hold it at standstill to measure R")
        else:
            raise IdentificationError("the rotor kept turning at standstill currents")
        v, i, w = r_holds(self.rec.arrays(), self.h)
        # the creep's back-emf with the configured Kb (the analysis redoes it with the measured one)
        self.R, v0 = fit.resistance(v - self.model.Kb * w, i)
        self.V0 = v0.value
        self.progress(f"R = {self.R.value:.4f} ohm +- {fit.Z * self.R.se:.4f} (V0 {self.V0 * 1e3:+.1f} mV)")

    def _phase_l(self):
        """A square wave at standstill: +-V_L for 60 ms each (> 3 L/R of the +-30 % family),
        played until ``L_HALVES`` halves are free of lost samples (the fit steps at a
        fixed period), at most ``L_CYCLES`` cycles."""
        self.progress("L: voltage steps at standstill")
        v_l = round(self.R.value * 0.8 * self.i_R, 3)
        half = int(round(0.06 / self.h))
        clean, cyc = 0, 0
        while clean < L_HALVES and cyc < L_CYCLES:
            names = (f"L{cyc}+", f"L{cyc}-")
            for name, sgn in zip(names, (1.0, -1.0)):
                self._tag = name
                for _ in range(half):
                    yield self.V0 + sgn * v_l
            # judged by the analysis' own rule
            tags = self.rec.tag[-(2 * half + 2):]
            for name in names:
                idx = [j for j, t in enumerate(tags) if t == name]
                if idx and l_segment_clean(tags, idx[0], idx[-1]):
                    clean += 1
            cyc += 1
        self._tag = "L-end"
        for _ in range(half):
            yield self.V0

    def _level(self, w_target: float, tag: str):
        """Open-loop voltage toward ``w_target`` rad/s, held until the speed is steady, then
        0.4 s of steady samples tagged ``tag``. Returns the steady means (V, i, w)."""
        h = self.h
        R = self.R.value
        kb = self.Kb_guess
        i_guess = self.rec.i[-1] if self.rec.i else 0.0
        v_target = self.V0 + R * i_guess + kb * w_target
        self._tag = tag + "-settle"
        w_hist = []
        steady_since = None
        moved = False
        v_cmd = self.rec.v[-1] if self.rec.v else 0.0
        for k in range(int(4.0 / h)):
            t, w, i, _p = self._sample
            w_hist.append(w)
            moved = moved or abs(w) > 0.05 * abs(w_target)
            if not moved and k * h > 1.5:
                # not turning: more voltage, up to what the current limit allows
                v_target *= 1.25
                if abs(v_target - self.V0) > self.R.value * 0.9 * self.limits.max_current + abs(kb * w_target):
                    raise IdentificationError(f"the motor does not turn within --max-current "
                                              f"{self.limits.max_current:g} A")
            # speed guard: never command more back-emf than the speed limit allows
            w_cap = 0.95 * self.limits.max_speed_rpm * RAD_S_PER_RPM
            v_cap = self.V0 + R * abs(i) + kb * w_cap
            v_cmd = self._governed(max(-v_cap, min(v_cap, v_target)), w, i)
            n20 = int(0.2 / h)
            if k * h > 0.8 and len(w_hist) > 2 * n20:
                a_now, a_before = np.mean(w_hist[-n20:]), np.mean(w_hist[-2 * n20:-n20])
                if abs(a_now - a_before) < 2e-3 * max(abs(a_now), 1.0):
                    steady_since = k
                    break
            yield v_cmd
        if steady_since is None:
            raise IdentificationError(f"no steady speed within 4 s toward {w_target * RPM_PER_RAD_S:+.0f} rpm")
        # The window spans whole revolutions (at least 0.4 s): the belt's ripple torque is
        # periodic in the shaft angle and averages out only over whole turns (over 2.1
        # turns at 320 rpm a 3 mN m harmonic leaves ~1 % of Tc in the mean current).
        self._tag = tag
        vs, is_, ws = [], [], []
        w_mean = float(np.mean(w_hist[-int(0.2 / h):]))
        turns = max(1, math.ceil(0.4 * abs(w_mean) / (2 * math.pi)))
        angle = 0.0
        for _ in range(int(2.0 / h)):
            yield v_cmd
            t, w, i, p = self._sample
            angle += abs(w) * h * p
            if p == 1:
                vs.append(v_cmd)
                is_.append(i)
                ws.append(w)
            if angle >= turns * 2 * math.pi - 0.5 * abs(w) * h:
                break
        return float(np.mean(vs)), float(np.mean(is_)), float(np.mean(ws))

    def _stop_rotor(self, tag: str):
        """0 V through the governor (braking within the current limit), then rest."""
        self._tag = tag
        for _ in range(int(3.0 / self.h)):
            t, w, i, _p = self._sample
            if abs(w) < 0.5 and abs(i) < 0.02:
                break
            yield self._governed(self.V0, w, i)
        for _ in range(int(0.2 / self.h)):
            yield self.V0

    def _phase_speed(self):
        lim, R = self.limits, self.R.value
        w_lim = lim.max_speed_rpm * RAD_S_PER_RPM
        if 0.85 * 0.25 * w_lim < 50.0 * RAD_S_PER_RPM:
            raise IdentificationError(f"--max-speed {lim.max_speed_rpm:g} rpm is too low: Kb and friction need "
                                      "steady speeds from 50 rpm (a quarter of 85 % of the limit)")
        # a low guess (the configured Kb less 30 %): the first level lands below its target
        self.Kb_guess = 0.7 * self.model.Kb
        self.steady: list[tuple[str, float, float, float]] = []
        for sgn in (1.0, -1.0):
            for n, f in enumerate((0.25, 0.5, 0.75, 1.0)):
                # the top speed: the limit, and what 90 % of the voltage limit reaches
                w_volt = (0.9 * lim.max_voltage - abs(self.V0) - R * 0.5) / self.Kb_guess
                w_top = 0.85 * min(w_lim, w_volt)
                if n == 0 and f * w_top < 50.0 * RAD_S_PER_RPM:
                    raise IdentificationError(f"--max-voltage {lim.max_voltage:g} V is too low: it reaches "
                                              f"{w_volt * RPM_PER_RAD_S:.0f} rpm, Kb and friction need 200")
                tag = f"S{'+' if sgn > 0 else '-'}{n}"
                self.progress(f"Kb, friction, J: steady speed {sgn * f * w_top * RPM_PER_RAD_S:+.0f} rpm")
                v, i, w = yield from self._level(sgn * f * w_top, tag)
                self.steady.append((tag, v, i, w))
                # Kb from the steady levels so far (through the origin)
                ws = np.array([s[3] for s in self.steady])
                ys = np.array([s[1] - self.V0 - R * s[2] for s in self.steady])
                self.Kb_guess = float(ws @ ys / (ws @ ws))
            yield from self._stop_rotor(f"stop{'+' if sgn > 0 else '-'}")
