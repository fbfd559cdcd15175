"""From the recording of :class:`~smofc_daemon.identify.experiments.Experiments` to the
model: L from the standstill steps, Kb = Kt from the steady speeds, B and Tc from the
steady currents, J from the transients between levels (after the run: the L fit takes
tens of milliseconds, more than a tick)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smofc_daemon.identify import fit
from smofc_daemon.identify.fit import Estimate


@dataclass
class Identified:
    R: Estimate
    L: Estimate
    Kt: Estimate
    Kb: Estimate
    J: Estimate
    B: Estimate
    Tc: Estimate
    V0: float  #: the amplifier's offset, V
    ripple_torque: float  #: p99 of the torque the model leaves at steady speed, N m
    #: for the report's figures
    data: dict


#: samples the fits at a fixed step skip: the first after a gap (ticks without samples, on
#: which the last command was held)
BAD = ("lost",)
KEYS = ("R", "L", "Kt", "Kb", "J", "B", "Tc")
UNITS = {"R": "ohm", "L": "H", "Kt": "N m/A", "Kb": "V s/rad", "J": "kg m^2", "B": "N m s/rad", "Tc": "N m"}


def l_segment_clean(tag, s: int, e: int) -> bool:
    """An L segment, samples ``s``..``e``, holds no gap, nor does the sample on either
    side (the fit steps at a fixed period from one to the other). ``tag``: any sequence."""
    return not any(t in BAD for t in tag[max(s - 1, 0):e + 2])


def _runs(tag: np.ndarray, name: str) -> np.ndarray:
    return np.flatnonzero(tag == name)


def r_holds(a: dict[str, np.ndarray], h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The standstill holds' settled samples: (the command over the step that ends at
    each, the current, the speed). The speed is not quite 0: a friction model smooth
    through zero (the emulator's tanh, a real rotor's micro-motion) lets the rotor creep,
    and its back-emf, ~1 mV at 0.15 A, is 0.5 % of the voltage."""
    tag = a["tag"]
    idx = np.concatenate([np.flatnonzero(tag == f"R{k}")[int(0.2 / h):] for k in range(6)])
    return a["v"][idx - 1], a["i"][idx], a["w"][idx]


def analyse(a: dict[str, np.ndarray], R: Estimate, V0: float, h: float, L_guess: float) -> Identified:
    tag, v, i, w, d = a["tag"], a["v"], a["i"], a["w"], a["d"]
    # R again, the creep's back-emf removed with the Kb the steady speeds give (one
    # iteration: Kb hardly depends on R, dR i / w)
    levels = sorted({t for t in tag if t.startswith("S") and not t.endswith("-settle")})
    # the steady windows' means (a window's runs hold no sample after a gap: tagged apart)
    runs = [_runs(tag, name) for name in levels]
    sv = np.array([np.mean(v[idx - 1]) for idx in runs])  # the command over the step that ends at the sample
    si = np.array([np.mean(i[idx]) for idx in runs])
    sw = np.array([np.mean(w[idx]) for idx in runs])
    kb0 = fit.back_emf(sv, si, sw, R, V0).value
    rv, ri, rw = r_holds(a, h)
    R, v0 = fit.resistance(rv - kb0 * rw, ri)
    V0 = v0.value
    # -- L: each half-period of the square wave is one segment (the sample before its
    # first command starts it; the step k -> k+1 has v[k-1] for d[k+1], then v[k])
    segs = []
    names = sorted({t for t in tag if t.startswith("L") and t[1:2].isdigit()})
    d_med = float(np.nanmedian(d))
    for name in names:
        idx = _runs(tag, name)
        s, e = int(idx[0]), int(idx[-1])
        if e + 2 > len(tag) or not l_segment_clean(tag, s, e):
            continue
        dd = np.where(np.isfinite(d[s + 1:e + 2]), d[s + 1:e + 2], d_med)
        segs.append((i[s:e + 2], v[s - 1:e + 1], v[s:e + 1], np.clip(dd, 0.0, h)))
    tau0 = L_guess / R.value
    L, l_rms = fit.inductance(segs, R, h, (0.2 * tau0, 5.0 * tau0))

    # -- steady speeds, with the R refitted
    Kb = fit.back_emf(sv, si, sw, R, V0)
    Kt = Kb  # SI units: the air gap's power balance, Kt i w = Kb w i

    # -- B, Tc, J: the torque balance integrated over each steady window and over each
    # transient between two levels of one direction (the start from rest and the stops
    # cross the Stribeck region). A speed at an interval's end: the mean of the good
    # samples among the 10 around it (at least 5); a window spans whole turns, so the
    # belt's ripple is the same at both ends.
    n10 = 10

    t = a["t"]
    good = ~np.isin(tag, BAD)

    def end_speed(k: int) -> float | None:
        sl = slice(k - n10 // 2, k + n10 // 2)
        ok = good[sl]
        return float(np.mean(w[sl][ok])) if ok.sum() >= n10 // 2 else None

    def interval(ka: int, kb: int):
        if ka - n10 < 0 or kb + n10 > len(w):
            return None
        wa, wb = end_speed(ka), end_speed(kb)
        if wa is None or wb is None:
            return None  # an end's speed rests on too few samples
        seg = slice(ka, kb + 1)
        # on the samples' own times: a tick without samples has no row, the integrands
        # are interpolated across it (the command was held on it)
        return [float(np.trapezoid(x, t[seg])) for x in (i[seg], w[seg], np.sign(w[seg]))] + [wb - wa]

    rows, trans = [], []
    for name in levels:
        idx = _runs(tag, name)
        r = interval(int(idx[0]), int(idx[-1]))
        if r is not None:
            rows.append(r)
    for sgn in "+-":
        for n in range(3):
            a_idx, b_idx = _runs(tag, f"S{sgn}{n}"), _runs(tag, f"S{sgn}{n + 1}")
            if len(a_idx) and len(b_idx):
                r = interval(int(a_idx[-1]), int(b_idx[0]))
                if r is not None:
                    rows.append(r)
                    trans.append(r)
    if len(trans) < 2 or len(rows) < 6:
        raise ValueError(f"lost samples left {len(trans)} of 6 speed transients and {len(rows) - len(trans)} of 8 "
                         "steady windows: B, Tc and J cannot be fitted")
    B, Tc, J = fit.mechanics(np.array(rows), Kt)
    trans = np.array(trans)
    dw = trans[:, 3]
    ti = Kt.value * trans[:, 0] - B.value * trans[:, 1] - Tc.value * trans[:, 2]  # the torque integrals, for the figure

    # -- what the model leaves at steady speed (belt ripple, the rest): the torque
    # balance with J dw/dt over 40 ms differences (quantisation: 0.08 rad/s / 40 ms)
    res = []
    for name in levels:
        idx = _runs(tag, name)
        k = idx[10:-10]
        dwdt = (w[k + 10] - w[k - 10]) / (20 * h)
        res.append(Kt.value * i[k] - B.value * w[k] - Tc.value * np.sign(w[k]) - J.value * dwdt)
    ripple = float(np.percentile(np.abs(np.concatenate(res)), 99)) if res else 0.0
    return Identified(
        R,
        L,
        Kt,
        Kb,
        J,
        B,
        Tc,
        V0,
        ripple,
        {
            "steady": {"V": sv, "i": si, "w": sw},
            "J": {"dw": np.array(dw), "torque_integral": np.array(ti)},
            "L_segments": segs,
            "L_rms": l_rms,
            "tau": L.value / R.value,
        },
    )
