"""What the identified model gives the controller: observer gains from its start-up
condition with the identified bounds, PI gains for stated bandwidths, and the detector's
allowance from a fault-free closed-loop stretch (Rice's level for a stated false-alarm
rate). The ITSM cascade needs no new gains: its law carries J/Kt, B, L, R and Kb of the
model, so its normalised gains (Gamma, kappa) keep their design on the identified model."""

from __future__ import annotations

import math

import numpy as np

from smofc_daemon.identify import fit
from smofc_daemon.identify.analysis import Identified

#: margin on the unmodelled torque the identification measured (belt ripple, the
#: parameters' intervals). A persistent load is not in it: the observer's load adaptation
#: learns it into its feed-forward; a load step's transient is what the detector's
#: observer-error widening is for
TORQUE_MARGIN = 1.5
#: stated closed-loop bandwidths of the PI cascade (the default's, tuned on the nominal plant)
CURRENT_BANDWIDTH = 300.0  #: rad/s
SPEED_BANDWIDTH = 47.0  #: rad/s
SPEED_PI_ZERO = 10.0  #: rad/s, ki_w / kp_w
#: the false-alarm rate the detector's allowance is set for (one in 1,000 h)
TARGET_FALSE_ALARMS_PER_S = 1.0 / (1000 * 3600.0)


def observer_gains(m: Identified, w_max: float, i_max: float) -> dict:
    """Super-twisting observer: C bounds |dw/dt - a_ff| by the identified bounds (1.5 x the
    measured ripple torque and the intervals of Tc, B w and Kt i, over the interval's
    lowest J); k2 = 4 C (alp = k2/2 = 2 C) and k1 10 % above the Davila-Fridman-Levant
    bound for it (core/observer.py's check)."""
    half = {k: fit.Z * getattr(m, k).se for k in ("Kt", "B", "Tc")}
    torque = TORQUE_MARGIN * (m.ripple_torque + half["Tc"] + half["B"] * w_max + half["Kt"] * i_max)
    J_low = m.J.value - fit.Z * m.J.se
    C = torque / J_low
    k2 = 4.0 * C
    alp = k2 / 2.0
    need = math.sqrt(2.0 / (alp - C)) * (alp + C) / math.sqrt(m.Kb.value / m.L.value)
    return {"max_unmodelled_accel": round(float(C), 3), "k2": round(float(k2), 3), "k1": round(float(1.1 * need), 3),
            "bound_torque_nm": float(torque)}


def pi_gains(m: Identified) -> dict:
    """Current loop: kp = w_i L, ki = w_i R (the zero cancels the electrical pole); speed
    loop: kp = w_w J/Kt, ki = kp x SPEED_PI_ZERO."""
    kp_w = float(SPEED_BANDWIDTH * m.J.value / m.Kt.value)
    return {
        "kp_i": round(float(CURRENT_BANDWIDTH * m.L.value), 5),
        "ki_i": round(float(CURRENT_BANDWIDTH * m.R.value), 4),
        "kp_w": round(kp_w, 5),
        "ki_w": round(kp_w * SPEED_PI_ZERO, 5),
    }


def detector(e_rpm: np.ndarray, e_f_rpm: np.ndarray, h: float) -> dict:
    """The CUSUM's allowance: the level the low-passed residual of the fault-free stretch
    would exceed once in 1,000 h were it Gaussian with its measured spread and crossing
    rate; the raw residual's level too, for the report."""
    s_f, s_r = float(np.std(e_f_rpm)), float(np.std(e_rpm))
    n_f, n_r = fit.upcrossings_per_s(e_f_rpm, h), fit.upcrossings_per_s(e_rpm, h)
    nu = fit.rice_level(s_f, n_f, TARGET_FALSE_ALARMS_PER_S)
    return {"cusum_drift_rpm": round(float(nu), 3),
            "raw_level_rpm": round(float(fit.rice_level(s_r, n_r, TARGET_FALSE_ALARMS_PER_S)), 3),
            "residual_filtered_std_rpm": s_f, "residual_filtered_upcrossings_per_s": n_f,
            "residual_std_rpm": s_r, "residual_upcrossings_per_s": n_r,
            "residual_mean_rpm": float(np.mean(e_rpm)), "stretch_s": len(e_rpm) * h,
            "target_false_alarms_per_hour": TARGET_FALSE_ALARMS_PER_S * 3600.0}
