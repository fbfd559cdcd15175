"""Online identification of the armature resistance (and optionally Kb) by RLS.

Why: the observer is model-based; a winding that warms up raises R, and a wrong R
biases the estimate by (R - R_hat) i / Kb: at +30 % R and 0.4 A that is ~19 rpm, more
than the 8 rpm threshold. While the sensor is trusted, eq. (1) averaged over one step,

    V - L (i_k - i_(k-1))/h = R (i_k + i_(k-1))/2 + Kb w_mid,

is linear in (R, Kb), with w_mid the encoder's speed over the step (a count
difference over exactly that step). Recursive least squares with forgetting tracks
it; the update freezes as soon as the residual grows (a sensor fault would otherwise
be learnt into R) and while the feedback runs on the estimate.
"""

from __future__ import annotations

from smofc_daemon.core.config import ModelParams, RlsConfig


class ResistanceIdentifier:
    def __init__(self, model: ModelParams, cfg: RlsConfig, h: float):
        self.cfg, self.h, self.L = cfg, h, model.L
        self.R0, self.Kb0 = model.R, model.Kb
        self.R, self.Kb = model.R, model.Kb
        # covariance: (0.1 R0)^2 and (0.05 Kb0)^2 prior spreads
        self.P = [[(0.1 * model.R) ** 2, 0.0], [0.0, (0.05 * model.Kb) ** 2]]
        self._i_prev: float | None = None
        self.frozen = False
        self.updates = 0

    def update(self, i: float, v_held: float, w_meas: float, trusted: bool) -> bool:
        """Feed one sample; returns True when the estimates moved."""
        i_prev, self._i_prev = self._i_prev, i
        self.frozen = not trusted
        if i_prev is None or not trusted:
            return False
        i_mid = 0.5 * (i + i_prev)
        if abs(i_mid) < self.cfg.min_current:
            return False
        y = v_held - self.L * (i - i_prev) / self.h
        lam = self.cfg.forgetting
        if self.cfg.identify_kb:
            phi = (i_mid, w_meas)
            P = self.P
            Pphi = (P[0][0] * phi[0] + P[0][1] * phi[1], P[1][0] * phi[0] + P[1][1] * phi[1])
            denom = lam + phi[0] * Pphi[0] + phi[1] * Pphi[1]
            k = (Pphi[0] / denom, Pphi[1] / denom)
            err = y - (self.R * phi[0] + self.Kb * phi[1])
            self.R += k[0] * err
            self.Kb += k[1] * err
            self.P = [[(P[0][0] - k[0] * Pphi[0]) / lam, (P[0][1] - k[0] * Pphi[1]) / lam],
                      [(P[1][0] - k[1] * Pphi[0]) / lam, (P[1][1] - k[1] * Pphi[1]) / lam]]
        else:
            p = self.P[0][0]
            y -= self.Kb * w_meas
            denom = lam + i_mid * p * i_mid
            k = p * i_mid / denom
            self.R += k * (y - self.R * i_mid)
            self.P[0][0] = min((p - k * i_mid * p) / lam, (0.5 * self.R0) ** 2)
        b = self.cfg.bounds
        self.R = min(max(self.R, self.R0 * (1 - b)), self.R0 * (1 + b))
        self.Kb = min(max(self.Kb, self.Kb0 * (1 - b)), self.Kb0 * (1 + b))
        self.updates += 1
        return True
