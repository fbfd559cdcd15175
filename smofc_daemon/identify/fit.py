"""The fits of the commissioning experiments: least squares with confidence intervals.

Pure functions of recorded arrays (SI units): what ``smofc identify`` measured goes in,
a parameter with its interval comes out. Intervals are ``Z`` standard errors either
side, the standard errors from the fit's own residual scatter (the larger of the
classical and the heteroscedasticity-consistent one), and a parameter computed from
another carries that one's interval (first-order propagation), as L the command
latency's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: standard errors either side of an interval: 4 (99.994 % for a Gaussian error). With 3
#: the truth fell outside in 2 of 21 checks over three motors (J -0.45 % at +-0.44 %, L
#: +2.1 % at +-1.9 %): the scatter of a fit does not see every systematic error
Z = 4.0
#: how well a command's latency is known, s: it is measured from the tick's deadline, the
#: drive samples at the SYNC's bus time (the wake-up, ~0.1 ms, between them); propagated
#: into L (about 9 % of L per ms)
LATENCY_SE_S = 150e-6


@dataclass(frozen=True)
class Estimate:
    value: float
    se: float  #: standard error, same unit

    @property
    def interval(self) -> tuple[float, float]:
        return (self.value - Z * self.se, self.value + Z * self.se)


def linear(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """y = X b by least squares: (b, standard errors of b, residual RMS)."""
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    n, p = X.shape
    if n <= p:
        raise ValueError(f"{n} points for {p} unknowns")
    b, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ b
    s2 = float(r @ r) / (n - p)
    inv = np.linalg.inv(X.T @ X)
    cov = s2 * inv
    # and the heteroscedasticity-consistent form (HC3, MacKinnon & White 1985): rows of
    # very different size and error (a 0.4 s steady window and a 1 s transient in one
    # fit) make the classical one optimistic; the larger of the two is kept
    lev = np.einsum("ij,jk,ik->i", X, inv, X)
    u = r / np.maximum(1.0 - lev, 1e-6)
    hc3 = inv @ (X.T * u * u) @ X @ inv
    se = np.sqrt(np.maximum(np.diag(cov), np.diag(hc3)))
    return b, se, math.sqrt(s2)


def resistance(v: np.ndarray, i: np.ndarray) -> tuple[Estimate, Estimate]:
    """Standstill holds: V = R i + V0 (V0: the amplifier's offset). (R ohm, V0 V)."""
    b, se, _ = linear(np.column_stack([i, np.ones_like(i)]), v)
    return Estimate(b[0], se[0]), Estimate(b[1], se[1])


def _simulate_current(tau: float, R: float, i0: float, v_before: np.ndarray, v_new: np.ndarray, d: np.ndarray,
                      h: float) -> np.ndarray:
    """Standstill current over a segment, exact per step: ``v_before`` holds for ``d`` s
    into each step, then ``v_new`` for the rest (the command's latency)."""
    out = np.empty(len(v_new) + 1)
    out[0] = i = i0
    for k in range(len(v_new)):
        a1 = math.exp(-d[k] / tau)
        i = a1 * i + (1.0 - a1) * v_before[k] / R
        a2 = math.exp(-(h - d[k]) / tau)
        i = a2 * i + (1.0 - a2) * v_new[k] / R
        out[k + 1] = i
    return out


def inductance(segments: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], R: Estimate,
               h: float, tau_range: tuple[float, float]) -> tuple[Estimate, float]:
    """Voltage steps at standstill, L from an output-error fit of tau = L/R (see
    :func:`_tau`); the latency's uncertainty (LATENCY_SE_S) is propagated by refitting with
    the latencies moved by it. Returns (L H, the fit's residual RMS A)."""
    tau, se_tau, rms = _tau(segments, R, h, tau_range)
    moved = [_tau([(i_m, vb, vn, np.clip(d + sgn * LATENCY_SE_S, 0.0, h)) for i_m, vb, vn, d in segments], R, h,
                  tau_range)[0] for sgn in (-1.0, 1.0)]
    se_lat = abs(moved[1] - moved[0]) / 2.0
    L = tau * R.value
    se_L = L * math.sqrt((se_tau / tau) ** 2 + (se_lat / tau) ** 2 + (R.se / R.value) ** 2)
    return Estimate(L, se_L), rms


def _tau(segments: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], R: Estimate,
         h: float, tau_range: tuple[float, float]) -> tuple[float, float, float]:
    """An output-error fit of tau = L/R (the noisy current is only compared, never fed
    back, so its noise biases nothing). A segment is (i measured at each sample, command
    of the step before, command of the step, delay of the step's command, s). Returns
    (tau s, its standard error, the fit's residual RMS A)."""

    def sse(tau: float) -> float:
        tot = 0.0
        for i_m, vb, vn, d in segments:
            sim = _simulate_current(tau, R.value, i_m[0], vb, vn, d, h)
            e = sim[1:] - i_m[1:]
            tot += float(e @ e)
        return tot

    # golden-section search on log tau: the SSE is unimodal in tau for a first-order step
    lo, hi = math.log(tau_range[0]), math.log(tau_range[1])
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = sse(math.exp(a)), sse(math.exp(b))
    for _ in range(60):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = sse(math.exp(a))
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = sse(math.exp(b))
    tau = math.exp(0.5 * (lo + hi))
    n = sum(len(s[0]) - 1 for s in segments)
    s2 = sse(tau) / (n - 1)
    # Gauss-Newton standard error of tau from the sensitivity of the simulated current
    dt = tau * 1e-4
    jac = []
    for i_m, vb, vn, d in segments:
        jac.append((_simulate_current(tau + dt, R.value, i_m[0], vb, vn, d, h)[1:]
                    - _simulate_current(tau - dt, R.value, i_m[0], vb, vn, d, h)[1:]) / (2 * dt))
    J = np.concatenate(jac)
    se_tau = math.sqrt(s2 / float(J @ J))
    return tau, se_tau, math.sqrt(s2)


def back_emf(v: np.ndarray, i: np.ndarray, w: np.ndarray, R: Estimate, v0: float) -> Estimate:
    """Steady speeds: V - V0 - R i = Kb w, through the origin. Kb V s/rad (= Kt N m/A)."""
    y = np.asarray(v) - v0 - R.value * np.asarray(i)
    b, se, _ = linear(np.asarray(w, dtype=float)[:, None], y)
    # R's own error moves every point by dR i: propagate it into the slope
    dkb_dr = -float(np.sum(np.asarray(i) * np.asarray(w)) / np.sum(np.asarray(w) ** 2))
    return Estimate(b[0], math.hypot(se[0], dkb_dr * R.se))


def mechanics(rows: np.ndarray, Kt: Estimate) -> tuple[Estimate, Estimate, Estimate]:
    """The torque balance integrated over intervals, Kt Int i dt = B Int w dt + Tc Int
    sign(w) dt + J (w_b - w_a), each row one interval (Int i, Int w, Int sign w, w_b - w_a):
    the steady windows (no speed left to change, but whatever is left is J's) and the
    transients between them, in one least squares. (B N m s/rad, Tc N m, J kg m^2); a Kt
    error scales all three (propagated)."""
    rows = np.asarray(rows, dtype=float)
    b, se, _ = linear(rows[:, 1:4], Kt.value * rows[:, 0])
    rel = Kt.se / Kt.value
    return tuple(Estimate(b[k], math.hypot(se[k], rel * b[k])) for k in range(3))  # type: ignore[return-value]


def rice_level(sigma: float, upcrossings_per_s: float, rate_per_s: float) -> float:
    """The level |x| a stationary Gaussian signal of standard deviation ``sigma`` and
    ``upcrossings_per_s`` mean up-crossings exceeds ``rate_per_s`` times a second (Rice:
    nu(u) = nu0 exp(-u^2 / 2 sigma^2), either sign)."""
    return sigma * math.sqrt(2.0 * math.log(max(2.0 * upcrossings_per_s / rate_per_s, 1.0 + 1e-12)))


def upcrossings_per_s(x: np.ndarray, h: float) -> float:
    """Mean up-crossings of a signal's mean, a second."""
    x = np.asarray(x, dtype=float) - float(np.mean(x))
    n = int(np.sum((x[:-1] < 0) & (x[1:] >= 0)))
    return n / (len(x) * h)
