"""Online identification of the armature resistance (and optionally Kb) by RLS.

Why: the observer is model-based; a winding that warms up raises R, and a wrong R
biases the estimate by (R - R_hat) i / Kb: at +30 % R and 0.4 A that is ~19 rpm, more
than the 8 rpm threshold. While the sensor is trusted, eq. (1) averaged over one step,

    V - L (i_k - i_(k-1))/h = R (i_k + i_(k-1))/2 + Kb w_mid,

is linear in (R, Kb), with w_mid the encoder's speed over the step (a count
difference over exactly that step). Recursive least squares with forgetting tracks
it; the update freezes as soon as the residual grows (a sensor fault would otherwise
be learnt into R) and while the feedback runs on the estimate.

With the winding's thermal model (core/thermal.py) R = R_amb g, g = 1 + alpha (T - T_amb)
from the heat the current dissipates: the regressor is g i and what is learnt is R_amb,
the resistance at ambient, which a warming winding does not move. The model moves R as
fast as the copper warms; the slow, rate-bounded learning here is left with the model's
own error (its C_th, R_th, the start temperature).
"""

from __future__ import annotations

from smofc_daemon.core.config import ModelParams, RlsConfig


class ResistanceIdentifier:
    def __init__(self, model: ModelParams, cfg: RlsConfig, h: float):
        self.cfg, self.h, self.L = cfg, h, model.L
        self.R0, self.Kb0 = model.R, model.Kb
        self.g = 1.0  #: R(T) / R_amb, from the thermal model (1 without one)
        self.Ra, self.Kb = model.R, model.Kb  #: the estimates in use: R at ambient (ohm), Kb (V s/rad)
        self.Ra_ls, self.Kb_ls = model.R, model.Kb  #: the least-squares estimates behind them
        self.R, self.R_ls = model.R, model.R  #: R at the winding's temperature, in use and LS: Ra g, Ra_ls g
        # covariance: (0.1 R0)^2 and (0.05 Kb0)^2 prior spreads
        self.P = [[(0.1 * model.R) ** 2, 0.0], [0.0, (0.05 * model.Kb) ** 2]]
        self._p00_max, self._p11_max = (0.5 * model.R) ** 2, (0.5 * model.Kb) ** 2
        self._i_prev: float | None = None
        self.frozen = False
        self.updates = 0
        self.lam = cfg.forgetting  #: the forgetting factor in force
        self._max_step: float | None = None  #: largest move a step, fraction of nominal (after commissioning)
        # the keys a tick reads, once (compiled.py's docstring: fields in C, the same doubles)
        self._min_current, self._identify_kb, self._bounds = cfg.min_current_a, cfg.identify_kb, cfg.bounds

    def end_commissioning(self) -> None:
        """From now on track with ``tracking_forgetting`` (a long memory), and let the
        estimates in use follow the least-squares ones at most ``max_rate_per_s`` of nominal
        a second."""
        if self.cfg.tracking_forgetting is not None:
            self.lam = self.cfg.tracking_forgetting
        if self.cfg.max_rate_per_s is not None:
            self._max_step = self.cfg.max_rate_per_s * self.h

    def set_temperature_factor(self, g: float) -> None:
        """The thermal model's R(T) / R_amb now (core/thermal.py)."""
        self.g = g
        self.R, self.R_ls = self.Ra * g, self.Ra_ls * g

    def update(self, i: float, v_held: float, w_meas: float, trusted: bool) -> bool:
        """Feed one sample; returns True when the estimates moved."""
        i_prev, self._i_prev = self._i_prev, i
        self.frozen = not trusted
        if i_prev is None or not trusted:
            return False
        i_mid = 0.5 * (i + i_prev)
        if abs(i_mid) < self._min_current:
            return False
        i_g = i_mid * self.g  # the regressor of R_amb
        y = v_held - self.L * (i - i_prev) / self.h
        lam = self.lam
        if self._identify_kb:
            # 2x2 symmetric covariance as scalars: no allocation in the loop's update
            P = self.P
            p00, p01, p11 = P[0][0], P[0][1], P[1][1]
            a0, a1 = p00 * i_g + p01 * w_meas, p01 * i_g + p11 * w_meas  # P phi
            denom = lam + i_g * a0 + w_meas * a1
            k0, k1 = a0 / denom, a1 / denom
            err = y - (self.Ra_ls * i_g + self.Kb_ls * w_meas)
            self.Ra_ls += k0 * err
            self.Kb_ls += k1 * err
            p00, p01, p11 = (p00 - k0 * a0) / lam, (p01 - k0 * a1) / lam, (p11 - k1 * a1) / lam
            # Covariance windup: at constant speed and current only one direction of (R,
            # Kb) is excited and the forgetting inflates the other without bound; cap each
            # variance at the prior's (0.5 R0)^2, (0.5 Kb0)^2 (the R-only branch does the same).
            cap = max(max(p00 / self._p00_max, p11 / self._p11_max), 1.0)  # max(a, b, c): a generic call
            P[0][0], P[0][1], P[1][0], P[1][1] = p00 / cap, p01 / cap, p01 / cap, p11 / cap
        else:
            p = self.P[0][0]
            y -= self.Kb_ls * w_meas
            denom = lam + i_g * p * i_g
            k = p * i_g / denom
            self.Ra_ls += k * (y - self.Ra_ls * i_g)
            self.P[0][0] = min((p - k * i_g * p) / lam, (0.5 * self.R0) ** 2)
        b = self._bounds
        self.Ra_ls = min(max(self.Ra_ls, self.R0 * (1 - b)), self.R0 * (1 + b))
        self.Kb_ls = min(max(self.Kb_ls, self.Kb0 * (1 - b)), self.Kb0 * (1 + b))
        self.follow()
        self.updates += 1
        return True

    def follow(self) -> None:
        """The estimates the observer uses toward the least-squares ones (R at ambient), at a
        bounded rate after commissioning: a slow drift passes (what the thermal model gets
        wrong, or a warming winding without one), a fault's fast growth does not. Both move by
        one common fraction of their way, along the line to
        the LS point: at one operating point the data fixes only R i + Kb w and LS wanders
        along the other direction; clamped one by one, the parameter with less way to go
        would arrive first and the estimate would drift (measured: 3 rpm in 60 s at 100 rpm
        over the bus on a motor whose model was exact)."""
        if self._max_step is None:
            self.Ra, self.Kb = self.Ra_ls, self.Kb_ls
        else:
            dr, dk = self.Ra_ls - self.Ra, self.Kb_ls - self.Kb
            need = max(abs(dr) / self.R0, abs(dk) / self.Kb0)
            f = 1.0 if need <= self._max_step else self._max_step / need
            self.Ra += f * dr
            self.Kb += f * dk
        g = self.g
        self.R, self.R_ls = self.Ra * g, self.Ra_ls * g
