"""Speed/current cascades: ITSM + super-twisting (the paper), PI and first-order SMC.

Each cascade maps (w_ref, dw_ref, w_c, i) to (i_ref, V). :meth:`output` computes the
command from the present integral states and changes nothing; :meth:`update` then
advances the integrals (after the command has left), with anti-windup: an integral
does not move while its loop's output is saturated in the direction it would push.

ITSM (paper eq. 9-12; the current loop, eq. 19-21, as reconstructed from our damaged copy)::

    e_w = w_ref - w_c,  sigma_w = e_w + Gamma_w Int(|e_w|^alpha sign e_w)
    i_ref = (J/Kt) [dw_ref + (B/J) w_c + Gamma_w |e_w|^alpha sign e_w
                    + k21 |sigma_w|^1/2 sign sigma_w + k22 Int(sign sigma_w)]

With i = i_ref, eq. (2) gives dsigma_w/dt = -k21 |sigma|^1/2 sign sigma
- k22 Int(sign sigma) + Delta/J: a super-twisting loop whose integral absorbs the load
(tests/test_fdi_controllers.py checks the sign). Likewise for the current:
V = L [di_ref + (R/L) i + (Kb/L) w_c + Gamma_i |e_i|^beta sign e_i
+ k31 |sigma_i|^1/2 sign sigma_i + k32 Int(sign sigma_i)].

alpha, beta: our copy reads "p > q > 0" (alpha > 1) but the finite-time claim needs
0 < alpha < 1 (the reaching law |e|^alpha with alpha < 1): we use p/q = 3/5.
"""

from __future__ import annotations

import math

from smofc_daemon.core.config import ControllerConfig, ModelParams


def spow(x: float, a: float) -> float:
    """|x|^a sign(x)."""
    # math.pow, not **: a float's ** is typed Any (a negative base gives a complex), which
    # the compiled core would box; for |x| > 0 both are the C library's pow()
    return math.copysign(math.pow(abs(x), a), x) if x != 0.0 else 0.0


def sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _clamp(x: float, lim: float) -> tuple[float, int]:
    """(clamped value, +1/-1 when clipped at the upper/lower limit, else 0)."""
    if x > lim:
        return lim, 1
    if x < -lim:
        return -lim, -1
    return x, 0


def current_step_gain(model: ModelParams, h: float) -> float:
    """A per sample of a current-loop correction of 1 A/s (in V = L (... + u)): over a
    sample of ``h`` s the winding's first-order lag (L/R) moves i by (1 - e^(-h R/L)) L/R u,
    A per (A/s). Continuous-time design assumes h u (h << L/R)."""
    tau = model.L / model.R
    return -math.expm1(-h / tau) * tau


def period_scaling(model: ModelParams, cfg: ControllerConfig, h: float) -> tuple[float, float]:
    """(ku, ki): what the current loop's feedback gains are multiplied by at a control
    period ``h`` longer than ``cfg.design_period_s``, so that each sample moves the current
    as a sample at the design period does (the loop's discrete response, step for step,
    is the one the gains were drawn for): ku = g(h_d)/g(h) on a correction term,
    ki = h_d/h more on what an integral gathers in a sample. At a 20 ms period on
    L/R = 10 ms the unscaled current loop of 2 ms gains moves i by more than twice its
    error in a sample (it alternates sample to sample); (1.0, 1.0) at or below h_d."""
    h_d = cfg.design_period_s
    if h <= h_d:
        return 1.0, 1.0
    return current_step_gain(model, h_d) / current_step_gain(model, h), h_d / h


class _Cascade:
    """A speed/current cascade: ``output`` the voltage of a sample (V), ``update`` its
    integrals after the command left."""

    def __init__(self, model: ModelParams, cfg: ControllerConfig, h: float) -> None:
        self.m, self.cfg, self.h = model, cfg, h
        self.ku, self.ki = period_scaling(model, cfg, h)
        self.i_ref = 0.0
        self.v = 0.0
        self.sigma_w = 0.0
        self.sigma_i = 0.0
        self._i_ref_prev = 0.0
        self.di_ref = 0.0  #: filtered di_ref/dt, A/s
        self._sat_i = 0
        self._sat_v = 0
        # the model's ratios and limits read once: the compiled core reads its own fields
        # in C, a dataclass's through Python's attribute lookup (the same doubles either way)
        m = model
        self._B_J, self._J_Kt, self._R_L, self._Kb_L = m.B / m.J, m.J / m.Kt, m.R / m.L, m.Kb / m.L
        self._L, self._i_max, self._v_max = m.L, m.max_current_a, m.max_voltage_v
        self._di_tau = cfg.current.di_ref_filter_s  #: s

    def output(self, w_ref: float, dw_ref: float, w_c: float, i: float) -> float:
        """The voltage for speed reference ``w_ref`` (rad/s; ``dw_ref`` rad/s^2), the speed
        fed back ``w_c`` (rad/s) and the current ``i`` (A)."""
        raise NotImplementedError

    def update(self) -> None:
        raise NotImplementedError

    def _di_ref_update(self) -> None:
        tau = self._di_tau
        raw = (self.i_ref - self._i_ref_prev) / self.h
        self.di_ref += self.h / (tau + self.h) * (raw - self.di_ref)
        self._i_ref_prev = self.i_ref


class ItsmCascade(_Cascade):
    def __init__(self, model: ModelParams, cfg: ControllerConfig, h: float) -> None:
        super().__init__(model, cfg, h)
        self.I_ew = 0.0  #: Int |e_w|^alpha sign e_w
        self.I_sw = 0.0  #: Int sign sigma_w
        self.I_ei = 0.0
        self.I_si = 0.0
        gi, ku, ki = cfg.current, self.ku, self.ki
        # the current loop's gains at this period (period_scaling): Gamma_i in the
        # command, Gamma_i in sigma_i's integral, kappa31, kappa32
        self._gi_u, self._gi_s, self._k31, self._k32 = gi.gamma * ku, gi.gamma * ki, gi.k31 * ku, gi.k32 * ku * ki
        g = cfg.speed
        self._alpha, self._gamma_w, self._k21, self._k22, self._beta = g.alpha, g.gamma, g.k21, g.k22, gi.beta

    def output(self, w_ref: float, dw_ref: float, w_c: float, i: float) -> float:
        e = w_ref - w_c
        pe = spow(e, self._alpha)
        gamma_w = self._gamma_w
        s = e + gamma_w * self.I_ew
        self._e, self._pe, self.sigma_w = e, pe, s
        u = dw_ref + self._B_J * w_c + gamma_w * pe + self._k21 * spow(s, 0.5) + self._k22 * self.I_sw
        self.i_ref, self._sat_i = _clamp(self._J_Kt * u, self._i_max)
        ei = self.i_ref - i
        pei = spow(ei, self._beta)
        si = ei + self._gi_s * self.I_ei
        self._ei, self._pei, self.sigma_i = ei, pei, si
        # di_ref/dt: the filtered difference of i_ref up to the previous sample.
        uv = (
            self.di_ref
            + self._R_L * i
            + self._Kb_L * w_c
            + self._gi_u * pei
            + self._k31 * spow(si, 0.5)
            + self._k32 * self.I_si
        )
        self.v, self._sat_v = _clamp(self._L * uv, self._v_max)
        return self.v

    def update(self) -> None:
        h = self.h
        # Anti-windup by conditional integration: hold an integral that would push a
        # saturated output further into its limit.
        if not (self._sat_i and sign(self._e) == self._sat_i):
            self.I_ew += h * self._pe
        if not (self._sat_i and sign(self.sigma_w) == self._sat_i):
            self.I_sw += h * sign(self.sigma_w)
        if not (self._sat_v and sign(self._ei) == self._sat_v):
            self.I_ei += h * self._pei
        if not (self._sat_v and sign(self.sigma_i) == self._sat_v):
            self.I_si += h * sign(self.sigma_i)
        self._di_ref_update()


class PiCascade(_Cascade):
    """The paper's PI baseline: speed PI -> current reference, current PI -> voltage."""

    def __init__(self, model: ModelParams, cfg: ControllerConfig, h: float) -> None:
        super().__init__(model, cfg, h)
        self.I_w = 0.0
        self.I_i = 0.0
        self._kp_i, self._ki_i = cfg.pi.kp_i * self.ku, cfg.pi.ki_i * self.ku * self.ki  #: at this period

    def output(self, w_ref: float, dw_ref: float, w_c: float, i: float) -> float:
        p, m = self.cfg.pi, self.m
        e = w_ref - w_c
        self._e, self.sigma_w = e, e
        self.i_ref, self._sat_i = _clamp(p.kp_w * e + p.ki_w * self.I_w, m.max_current_a)
        ei = self.i_ref - i
        self._ei, self.sigma_i = ei, ei
        self.v, self._sat_v = _clamp(self._kp_i * ei + self._ki_i * self.I_i, m.max_voltage_v)
        return self.v

    def update(self) -> None:
        if not (self._sat_i and sign(self._e) == self._sat_i):
            self.I_w += self.h * self._e
        if not (self._sat_v and sign(self._ei) == self._sat_v):
            self.I_i += self.h * self._ei
        self._di_ref_update()


class SmcCascade(_Cascade):
    """First-order sliding mode with a boundary layer (sat instead of sign), both loops."""

    def __init__(self, model: ModelParams, cfg: ControllerConfig, h: float) -> None:
        super().__init__(model, cfg, h)
        self._k_i = cfg.smc.k_i * self.ku  #: at this period

    def output(self, w_ref: float, dw_ref: float, w_c: float, i: float) -> float:
        g, m = self.cfg.smc, self.m
        e = w_ref - w_c
        self.sigma_w = e
        u = dw_ref + (m.B / m.J) * w_c + g.k_w * max(-1.0, min(1.0, e / g.phi_w))
        self.i_ref, self._sat_i = _clamp(m.J / m.Kt * u, m.max_current_a)
        ei = self.i_ref - i
        self.sigma_i = ei
        uv = self.di_ref + (m.R / m.L) * i + (m.Kb / m.L) * w_c + self._k_i * max(-1.0, min(1.0, ei / g.phi_i))
        self.v, self._sat_v = _clamp(m.L * uv, m.max_voltage_v)
        return self.v

    def update(self) -> None:
        self._di_ref_update()


CASCADES: dict[str, type[_Cascade]] = {"itsm": ItsmCascade, "pi": PiCascade, "smc": SmcCascade}


def make_cascade(model: ModelParams, cfg: ControllerConfig, h: float) -> _Cascade:
    return CASCADES[cfg.kind](model, cfg, h)
