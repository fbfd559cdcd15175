"""The IMDU plant: a brushed DC motor driving a belt-coupled inertial load.

Paper eq. (1)-(2) (Kommuri et al., IEEE TIE 2017)::

    di/dt = -(R/L) i - (Kb/L) w + V/L
    dw/dt =  (Kt/J) i - (B/J) w - Delta/J

with Delta = Stribeck/Coulomb friction (smooth through zero speed) + belt torque
ripple (a function of shaft angle) + load-torque events. The voltage reaching the
armature comes from a linear amplifier with voltage rails and a current limit.

Integration: the linear part (i, w, theta) is solved exactly over each sub-step for
inputs held over it (zero-order hold of V and of Delta), so the electrical mode is
exact whatever its time constant; Delta is re-evaluated every sub-step (default 50 us),
which keeps friction through zero speed and ripple accurate between samples.

The defaults are the nominal motor and rig of ``smofc_common/nominal.py`` (Table I of
the paper is lost in our copy; the reasoning is there). Units are SI throughout: V, A,
ohm, H, N m, rad, rad/s, kg m^2, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from hw.params import LoadEvent, PlantParams


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    m = a / (2.0**squarings)
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ m / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


#: Load.kind's codes
STEP: Final = 0
PULSE: Final = 1
PERIODIC: Final = 2


class Load:
    """A load event's fields as the sub-step reads them (hw.params.LoadEvent's, copied
    once: the compiled plant reads its own fields in C, a dataclass's through Python's
    attribute lookup)."""

    def __init__(self, ev: LoadEvent) -> None:
        self.kind = {"step": STEP, "pulse": PULSE}.get(ev.kind, PERIODIC)
        self.at_s, self.magnitude, self.duration_s, self.period_s = ev.at_s, ev.magnitude, ev.duration_s, ev.period_s
        self.sine = ev.shape == "sine"


@dataclass
class PlantState:
    i: float = 0.0  #: armature current, A
    w: float = 0.0  #: shaft speed, rad/s
    theta: float = 0.0  #: shaft angle, rad (unwrapped)
    temp: float = 25.0  #: winding temperature, degC
    t: float = 0.0  #: plant time, s


class Plant:
    """Deterministic IMDU model advanced in fixed sub-steps of ``substep_us``."""

    def __init__(self, p: PlantParams):
        self.p = p
        s = p.scale
        self.R0 = p.motor.R * s.r_scale
        self.L = p.motor.L * s.l_scale
        self.Kt = p.motor.Kt * s.k_scale
        self.Kb = p.motor.Kb * s.k_scale
        self.J = p.motor.J * s.j_scale
        self.B = p.motor.B * s.b_scale
        self.h = p.substep_us * 1e-6
        # what a sub-step reads, copied out of the parameter dataclasses once: the compiled
        # plant reads its own fields in C, a dataclass's through Python's attribute lookup
        amp, f, th = p.amplifier, p.friction, p.thermal
        self._vmax, self._imax = amp.max_voltage_v, amp.max_current_a
        self._gain = self.L / amp.current_limit_tau_s  #: the current limit's loop gain, V/A
        self._Tc, self._dT, self._ws, self._eps = f.Tc, f.Ts - f.Tc, f.ws, f.eps
        self._has_fric = bool(f.Tc or f.Ts)
        self._has_loads = bool(p.loads)
        self._loads = tuple(Load(ev) for ev in p.loads)
        self._thermal = th.enabled
        self._alpha, self._T_amb, self._R_th, self._C_th = th.alpha, th.T_amb, th.R_th, th.C_th
        self.state = PlantState(temp=p.thermal.T_start if p.thermal.enabled else p.thermal.T_amb)
        self.R = self._resistance()
        self._discretise()
        #: what the amplifier put on the armature during the last sub-step, V
        self.voltage_applied = 0.0
        self.current_limited = False
        self.voltage_saturated = False
        #: load + ripple + friction torque of the last sub-step, N m (Delta of eq. 2)
        self.delta = 0.0
        self.load_torque = 0.0
        self._ripple = [(r.amplitude, r.cycles_per_rev, r.phase) for r in p.ripple if r.amplitude > 0]
        #: shaft angle at the end of each recent sub-step (for fixed-window encoders), rad: a
        #: ring of ``len(_hist)``, the latest at ``_hist_at``, ``_hist_n`` of it filled (a
        #: deque's append was a Python method call per sub-step from the compiled plant)
        self._hist: list[float] = [0.0]
        self._hist_at = 0
        self._hist_n = 1

    def keep_history(self, duration: float) -> None:
        """Remember the shaft angle over the last ``duration`` s (whole sub-steps)."""
        n = int(round(duration / self.h)) + 1
        self._hist = [self.state.theta] * n
        self._hist_at, self._hist_n = 0, 1

    def theta_ago(self, duration: float) -> float:
        """Shaft angle ``duration`` s ago (as far back as the history goes), rad."""
        n = min(int(round(duration / self.h)), self._hist_n - 1)
        return self._hist[(self._hist_at - n) % len(self._hist)]

    # ----------------------------------------------------------- parameters
    def _resistance(self) -> float:
        if not self._thermal:
            return self.R0
        return self.R0 * (1.0 + self._alpha * (self.state.temp - self._T_amb))

    def _discretise(self) -> None:
        """Exact ZOH transition of x = (i, w, theta) for inputs u = (V, Delta)."""
        R, L, Kb, Kt, J, B = self.R, self.L, self.Kb, self.Kt, self.J, self.B
        m = np.zeros((5, 5))
        m[0, 0], m[0, 1], m[0, 3] = -R / L, -Kb / L, 1.0 / L
        m[1, 0], m[1, 1], m[1, 4] = Kt / J, -B / J, -1.0 / J
        m[2, 1] = 1.0
        e = [[float(v) for v in row] for row in expm(m * self.h)[:3]]
        # fixed-length tuples of floats: plain C doubles in the compiled plant
        self._phi: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]] = (
            (e[0][0], e[0][1], e[0][2]), (e[1][0], e[1][1], e[1][2]), (e[2][0], e[2][1], e[2][2]))
        self._gam: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
            (e[0][3], e[0][4]), (e[1][3], e[1][4]), (e[2][3], e[2][4]))
        self._R_disc = R

    def set_resistance_scale(self, factor: float) -> None:
        """Scale the ambient resistance to ``factor`` x nominal (drift studies)."""
        self.R0 = self.p.motor.R * self.p.scale.r_scale * factor
        self.R = self._resistance()
        if abs(self.R - self._R_disc) > 1e-3 * self._R_disc:
            self._discretise()

    # -------------------------------------------------------------- torques
    def friction_torque(self, w: float) -> float:
        """Nonlinear friction (viscous B w is in the linear part), N m."""
        f = self.p.friction
        if f.Tc == 0.0 and f.Ts == 0.0:
            return 0.0
        return (f.Tc + (f.Ts - f.Tc) * math.exp(-((w / f.ws) ** 2))) * math.tanh(w / f.eps)

    def ripple_torque(self, theta: float) -> float:
        return sum(a * math.sin(n * theta + ph) for a, n, ph in self._ripple)

    def load(self, t: float) -> float:
        """Load torque of every event at ``t`` s, N m."""
        total = 0.0
        for ev in self._loads:
            if t < ev.at_s:
                continue
            if ev.kind == STEP:
                total += ev.magnitude
            elif ev.kind == PULSE:
                if t < ev.at_s + ev.duration_s:
                    total += ev.magnitude
            else:
                phase = 2.0 * math.pi * (t - ev.at_s) / ev.period_s
                if ev.sine:
                    total += ev.magnitude * math.sin(phase)
                else:
                    total += ev.magnitude if math.sin(phase) >= 0 else -ev.magnitude
        return total

    # ------------------------------------------------------------ stepping
    def substep(self, v_cmd: float) -> None:
        """One sub-step of ``h`` with ``v_cmd`` (V) commanded."""
        self._run(v_cmd, 1)

    def advance(self, v_cmd: float, duration: float) -> int:
        """Hold ``v_cmd`` (V) for ``duration`` (s), rounded to whole sub-steps."""
        n = int(round(duration / self.h))
        if n > 0:
            self._run(v_cmd, n)
        return n

    def _run(self, v_cmd: float, n: int) -> None:
        """``n`` sub-steps: the amplifier (saturation, current limit), the torques of Delta
        (load events, friction, ripple), the exact ZOH transition, the thermal model.
        The one implementation of a sub-step; the state lives in locals while it runs
        (a third of the cost of attribute access per sub-step)."""
        st = self.state
        i, w, th, t = st.i, st.w, st.theta, st.t
        R, Kb, h = self.R, self.Kb, self.h
        gain = self._gain
        vmax, imax = self._vmax, self._imax
        Tc, dT, ws, eps = self._Tc, self._dT, self._ws, self._eps
        has_fric = self._has_fric
        ripple = self._ripple
        has_loads = self._has_loads
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._phi
        (g00, g01), (g10, g11), (g20, g21) = self._gam
        hist, at, filled = self._hist, self._hist_at, self._hist_n
        cap = len(hist)
        va = v_cmd
        sat = limited = False
        delta = load = i2 = 0.0
        for _ in range(n):
            va = v_cmd
            sat = False
            if va > vmax:
                va, sat = vmax, True
            elif va < -vmax:
                va, sat = -vmax, True
            # The current limit acts like a fast inner loop of the amplifier: it takes
            # away whatever voltage would push |i| past i_max within current_limit_tau_s.
            back = R * i + Kb * w
            hi = back + gain * (imax - i)
            lo = back + gain * (-imax - i)
            limited = False
            if va > hi:
                va, limited = hi, True
            elif va < lo:
                va, limited = lo, True
            if va > vmax:
                va, sat = vmax, True
            elif va < -vmax:
                va, sat = -vmax, True
            load = self.load(t) if has_loads else 0.0
            delta = load
            if has_fric:
                x = w / ws
                delta += (Tc + dT * math.exp(-x * x)) * math.tanh(w / eps)
            for a, nn, ph in ripple:
                delta += a * math.sin(nn * th + ph)
            i_old = i
            i, w, th = (p00 * i + p01 * w + p02 * th + g00 * va + g01 * delta,
                        p10 * i + p11 * w + p12 * th + g10 * va + g11 * delta,
                        p20 * i + p21 * w + p22 * th + g20 * va + g21 * delta)
            t += h
            at = at + 1 if at + 1 < cap else 0
            hist[at] = th
            if filled < cap:
                filled += 1
            i2 += i_old * i_old
        if self._thermal:
            # once per call, not per sub-step: the winding's time constant (R_th C_th, ~100 s)
            # against at most a control period here; the heat is that of every sub-step
            st.temp += h * (i2 * self.R - n * (st.temp - self._T_amb) / self._R_th) / self._C_th
            self.R = self._resistance()
            if abs(self.R - self._R_disc) > 1e-3 * self._R_disc:
                self._discretise()
        st.i, st.w, st.theta, st.t = i, w, th, t
        self._hist_at, self._hist_n = at, filled
        self.voltage_applied, self.current_limited, self.voltage_saturated = va, limited, sat
        self.delta, self.load_torque = delta, load

    def advance_to(self, t: float, v_cmd: float) -> int:
        """Hold ``v_cmd`` until plant time reaches ``t`` (s), to the nearest sub-step below."""
        n = int((t - self.state.t) / self.h + 1e-9)
        if n <= 0:
            return 0
        return self.advance(v_cmd, n * self.h)

    @property
    def finite(self) -> bool:
        st = self.state
        return math.isfinite(st.i) and math.isfinite(st.w) and math.isfinite(st.theta)

    def steady_speed(self, v: float) -> float:
        """Speed under constant ``v`` without friction, ripple or load, rad/s."""
        return self.Kt * v / (self.R * self.B + self.Kt * self.Kb)
