"""Generalised super-twisting speed observer on the current dynamics.

The paper's eq. (4)-(8) are lost in our copy; this is the standard form they cite
(Moreno & Osorio, IEEE TAC 57(4), 2012), with s = i_hat - i::

    di_hat/dt = -(R/L) i_hat + V/L + (Kb/L) zeta
    zeta      = -k1 phi1(s) + z ,   dz/dt = -k2 phi2(s) - a_ff
    phi1(s)   = |s|^(1/2) sign(s) + k3 s
    phi2(s)   = (1/2) sign(s) + (3/2) k3 |s|^(1/2) sign(s) + k3^2 s

On the sliding set s = 0 the plant's eq. (1) gives zeta = -w, so the speed estimate
is w_hat = -z: continuous, no low-pass filter. The speed is the unknown input of the
current channel; z must follow it, so k2 must dominate the part of dw/dt the
observer does not know. ``a_ff`` (ours, optional) is the known part: the mechanical
model (Kt i - B w_hat - Tc tanh(w_hat/eps) - T_hat)/J with the measured current, so the
sliding term only covers the model error (ripple, friction mismatch, load changes),
not the whole acceleration of a reversal. T_hat (ours) learns the persistent part of
that error (a constant load): in sliding, k2 phi2 equals (T_hat - T_load)/J on
average, so dT_hat/dt = -lambda J k2 phi2 drives it to the load at rate lambda. Then k2
need only exceed the *change* of the unmodelled acceleration, not a standing load.
(A fixed k2 cannot be both quiet at constant speed and fast through a reversal; the
feedforward is how the defaults in core/config.py have both.)

Discretisation: implicit in the sliding terms, exact in the linear part. Over one
step the current channel is solved exactly for V and zeta held (Ad = exp(-R h/L),
Bd = (1 - Ad)/R), and zeta, z are taken at the end of the step (backward Euler), so
with w = Ad i_hat + Bd (V + Kb z) - i+ the new s solves
s + c1 phi1(s) + c2 phi2(s) = w, c1 = Bd Kb k1, c2 = Bd Kb h k2, exactly, with the
set-valued sign at 0 (Brogliato, Polyakov, Efimov, IEEE TAC 2020): no numerical
chattering at 2 ms. With s = sign(w) r^2 the equation is a r^2 + b r + c2/2 = |w|,
a quadratic in r. (the forward-Euler form of the reconstruction notes uses Euler for the -(R/L) i_hat term;
at h R/L = 0.2 that leaves a 0.16 rpm error under a varying voltage, which the exact
ZOH removes.)
"""

from __future__ import annotations

import math

from mypy_extensions import mypyc_attr

from smofc_daemon.core.config import ModelParams, ObserverConfig


@mypyc_attr(allow_interpreted_subclasses=True)
class SpeedObserver:
    """What the control core and the daemon call on an observer (all of it). Speeds rad/s,
    currents A, voltages V, times s. A new one subclasses this, is registered in
    :data:`OBSERVERS` and its name added to ``observer.kind``'s choices (core/config.py).
    A base class rather than a Protocol: the compiled core calls a compiled observer's
    methods directly in C, and a Python subclass still plugs in (interpreted subclasses
    allowed)."""

    def __init__(self, model: ModelParams, cfg: ObserverConfig, h: float) -> None:
        #: the current error i_hat - i after the last step (A): 0 on the sliding set; how
        #: far the observer is from converged (the adaptive threshold widens with it)
        self.s = 0.0

    @property
    def w_hat(self) -> float:
        """The speed estimate of the last step, rad/s."""
        raise NotImplementedError

    @staticmethod
    def check(model: ModelParams, cfg: ObserverConfig) -> list[str]:
        """Start-up check of the gains: one line per violated condition (empty: fine)."""
        return []

    def set_step(self, h: float) -> None:
        """The next update closes ``h`` s (a multiple of the period after missed samples)."""
        raise NotImplementedError

    def set_delay(self, delay: float) -> None:
        """The last command reached the drive ``delay`` s after its sample."""
        raise NotImplementedError

    def set_electrical(self, R: float, Kb: float) -> None:
        """New R (ohm) and Kb (V s/rad), from online identification."""
        raise NotImplementedError

    def reset(self, i: float, w: float) -> None:
        """Restart from a measured current and speed (after SAFE_STOP)."""
        raise NotImplementedError

    def update(self, i_meas: float, v_held: float, v_before: float | None = None) -> float:
        """One sample: the current now, the command held over the step and the one before
        it (held for the command delay) -> the speed estimate w_hat."""
        raise NotImplementedError


class GainError(ValueError):
    """The observer gains do not meet the sufficient conditions for the configured bound."""


def check_gains(model: ModelParams, cfg: ObserverConfig) -> list[str]:
    """The configured observer's start-up check of its gains; return the violations."""
    return OBSERVERS[cfg.kind].check(model, cfg)


def _check_super_twisting(model: ModelParams, cfg: ObserverConfig) -> list[str]:
    """Sufficient conditions for finite-time convergence; return the violations.

    In the scaled error x1 = s L/Kb the error dynamics are a super-twisting system
    x1' = -(R/L) x1 - lam |x1|^1/2 sign(x1) + x2, x2' = -alp sign(x1) + rho with
    lam = k1 sqrt(Kb/L), alp = k2/2 (phi2 carries the 1/2) and |rho| <= C (k3 = 0
    part; the linear k3 terms only add damping). Davila, Fridman, Levant (IEEE TAC
    2005): alp > C and lam > sqrt(2/(alp - C)) (alp + C) suffice (the -(R/L) x1 term
    is stabilising and is left out, which keeps the test conservative).
    """
    c = cfg.max_unmodelled_accel
    alp = cfg.k2 / 2.0
    out = []
    if alp <= c:
        out.append(f"observer.k2: {cfg.k2:g} is too small (allowed: > 2 C = {2 * c:g} for max_unmodelled_accel C = "
                   f"{c:g} rad/s^2)")
    else:
        need = math.sqrt(2.0 / (alp - c)) * (alp + c) / math.sqrt(model.Kb / model.L)
        if cfg.k1 <= need:
            out.append(f"observer.k1: {cfg.k1:g} is too small (allowed: > {need:.3g} for k2 = {cfg.k2:g}, C = {c:g} "
                       f"rad/s^2, Kb/L = {model.Kb / model.L:.3g})")
    return out


class SuperTwistingObserver(SpeedObserver):
    """State: i_hat (A) and z (rad/s, = -w_hat). Step: :meth:`update` per sample."""

    @staticmethod
    def check(model: ModelParams, cfg: ObserverConfig) -> list[str]:
        return _check_super_twisting(model, cfg)

    def __init__(self, model: ModelParams, cfg: ObserverConfig, h: float):
        super().__init__(model, cfg, h)
        self.cfg = cfg
        # the gains read once: the compiled core reads its own fields in C, a dataclass's
        # through Python's attribute lookup (the same doubles either way)
        self._k1, self._k2, self._k3 = cfg.k1, cfg.k2, cfg.k3
        self._ff, self._adapt = cfg.acceleration_feedforward, cfg.load_adaptation
        self.h = h
        self.L = model.L
        self.J = model.J
        self.Kt = model.Kt
        self.B = model.B
        self.Tc = model.Tc
        self.eps = model.friction_eps
        self.delay = model.command_delay_s
        self.set_electrical(model.R, model.Kb)
        self.i_hat = 0.0
        self.z = 0.0
        self.s = 0.0  #: sliding variable after the last step, A
        self.T_hat = 0.0  #: learnt persistent unmodelled torque (load), N m
        self._i_prev = 0.0

    def set_step(self, h: float) -> None:
        """Change the step length (s): a sample that closes two periods (one missed)."""
        if h != self.h:
            self.h = h
            self.set_electrical(self.R, self.Kb)

    def set_electrical(self, R: float, Kb: float) -> None:
        """Use new R (ohm) and Kb (V s/rad), e.g. from online identification."""
        self.R, self.Kb = R, Kb
        h, L = self.h, self.L
        self._ad = math.exp(-R * h / L)
        self._bd = (1.0 - self._ad) / R
        self.set_delay(self.delay)
        g = self._bd * Kb  # replaces h Kb / L of the forward-Euler form
        self._g = g
        self._c1 = g * self._k1
        self._c2 = g * h * self._k2
        k3 = self._k3
        self._a = 1.0 + self._c1 * k3 + self._c2 * k3 * k3
        self._b = self._c1 + 1.5 * self._c2 * k3

    def set_delay(self, delay: float) -> None:
        """The command reaches the drive ``delay`` s after the sample: the old voltage
        holds for delay, the new one for h - delay (exact ZOH weights of the two)."""
        R, L, h = self.R, self.L, self.h
        self.delay = d = min(max(delay, 0.0), h)
        a_late = math.exp(-R * (h - d) / L)
        self._b_old = a_late * (1.0 - math.exp(-R * d / L)) / R
        self._b_new = (1.0 - a_late) / R

    @property
    def w_hat(self) -> float:
        """Speed estimate, rad/s."""
        return -self.z

    def reset(self, i: float, w: float) -> None:
        self.i_hat, self.z, self.s, self._i_prev = i, -w, 0.0, i

    def update(self, i_meas: float, v_held: float, v_before: float | None = None) -> float:
        """Advance one sample: ``i_meas`` (A) now; ``v_held`` (V) the command of the last
        sample, ``v_before`` the one before it (it held for ``command_delay`` into the
        step; ``None``: ``v_held`` held the whole step). Returns w_hat (rad/s)."""
        h = self.h
        z = self.z
        if self._ff:
            w_hat = -z
            i_mid = 0.5 * (i_meas + self._i_prev)
            fric = self.Tc * math.tanh(w_hat / self.eps)
            a_ff = (self.Kt * i_mid - self.B * w_hat - fric - self.T_hat) / self.J
            z -= h * a_ff
        self._i_prev = i_meas
        i_hat = self.i_hat
        if v_before is None:
            v_part = self._bd * v_held
        else:
            v_part = self._b_old * v_before + self._b_new * v_held
        w = self._ad * i_hat + v_part + self._bd * self.Kb * z - i_meas
        c2 = self._c2
        aw = abs(w)
        if aw <= 0.5 * c2:
            # Inside the set-valued sign: the step lands exactly on s = 0.
            self.s = 0.0
            self.z = z - w / self._g
            self.i_hat = i_meas
            inj = w / (self._g * h)  # k2 phi2 at the set-valued sign
        else:
            a, b = self._a, self._b
            r = (-b + math.sqrt(b * b + 4.0 * a * (aw - 0.5 * c2))) / (2.0 * a)
            sg = 1.0 if w > 0 else -1.0
            s = sg * r * r
            k3 = self._k3
            phi2 = sg * (0.5 + 1.5 * k3 * r) + k3 * k3 * s
            self.s = s
            self.z = z - h * self._k2 * phi2
            self.i_hat = i_meas + s
            inj = self._k2 * phi2
        if self._ff and self._adapt > 0:
            self.T_hat -= h * self._adapt * self.J * inj
        return -self.z


#: observer.kind -> class (each a :class:`SpeedObserver`)
OBSERVERS: dict[str, type[SpeedObserver]] = {"super_twisting": SuperTwistingObserver}


def make_observer(model: ModelParams, cfg: ObserverConfig, h: float) -> SpeedObserver:
    return OBSERVERS[cfg.kind](model, cfg, h)
