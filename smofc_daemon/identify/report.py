"""The commissioning's outputs: ``identification.json`` (the numbers), ``identified.yaml``
(a daemon config ``smofc run --config`` and ``smofc sim --config`` take as it is) and
``report.md`` with the fits drawn."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np
import yaml

from smofc_common.config import load_yaml
from smofc_common.units import RPM_PER_RAD_S
from smofc_daemon.identify import derive, fit
from smofc_daemon.identify.analysis import KEYS, UNITS, Identified


def _core_section(m: Identified, obs: dict, pi: dict, fdi: dict) -> dict:
    return {
        "model": {k: float(f"{getattr(m, k).value:.6g}") for k in KEYS},
        "observer": {"k1": obs["k1"], "k2": obs["k2"], "max_unmodelled_accel": obs["max_unmodelled_accel"]},
        "fdi": {"cusum_drift_rpm": fdi["cusum_drift_rpm"]},
        "controller": {"pi": pi},
    }


def identified_yaml(config_path: str | None, cfg, core: dict) -> str:
    """The given config (or just its bus) with the identified core keys merged in."""
    from smofc_common.config import deep_merge

    base = load_yaml(config_path) if config_path else {"can": dict(cfg.can)}
    base = deep_merge(base, {"core": core})
    head = (f"# written by smofc identify on {datetime.datetime.now().isoformat(timespec='seconds')}: the model, the\n"
            "# observer gains, the PI gains and the detector's allowance derived from the measured motor\n"
            "# (identification.json has every value with its interval). Run: smofc run --config THIS_FILE\n")
    return head + yaml.safe_dump(base, sort_keys=False)


def _figures(out: Path, m: Identified, stretch_e: np.ndarray, stretch_ef: np.ndarray, h: float) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smofc_daemon.identify.fit import _simulate_current

    names = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    ax = axes[0][0]
    for j, (i_m, vb, vn, d) in enumerate(m.data["L_segments"][:4]):
        t = np.arange(len(i_m)) * h * 1e3
        sim = _simulate_current(m.data["tau"], m.R.value, i_m[0], vb, vn, d, h)
        ax.plot(t, i_m, ".", ms=3, color=f"C{j}")
        ax.plot(t, sim, "-", color=f"C{j}", lw=1)
    ax.set_title(f"L: standstill steps (dots) and the fit, L = {m.L.value * 1e3:.3f} mH", fontsize=9)
    ax.set_xlabel("ms into the step")
    ax.set_ylabel("A")
    st = m.data["steady"]
    ax = axes[0][1]
    ax.plot(st["w"] * RPM_PER_RAD_S, st["V"] - m.V0 - m.R.value * st["i"], "o")
    ws = np.linspace(min(st["w"]), max(st["w"]), 10)
    ax.plot(ws * RPM_PER_RAD_S, m.Kb.value * ws, "-")
    ax.set_title(f"Kb: V - V0 - R i against speed, Kb = {m.Kb.value:.5f} V s/rad", fontsize=9)
    ax.set_xlabel("rpm")
    ax.set_ylabel("V")
    ax = axes[1][0]
    ax.plot(st["w"] * RPM_PER_RAD_S, m.Kt.value * st["i"] * 1e3, "o")
    ax.plot(ws * RPM_PER_RAD_S, (m.B.value * ws + m.Tc.value * np.sign(ws)) * 1e3, "-")
    ax.set_title(f"friction: Kt i against speed, B = {m.B.value:.3g}, Tc = {m.Tc.value:.4f} N m", fontsize=9)
    ax.set_xlabel("rpm")
    ax.set_ylabel("mN m")
    ax = axes[1][1]
    jd = m.data["J"]
    ax.plot(jd["dw"], jd["torque_integral"] * 1e3, "o")
    xs = np.linspace(min(0, min(jd["dw"])), max(0, max(jd["dw"])), 10)
    ax.plot(xs, m.J.value * xs * 1e3, "-")
    ax.set_title(f"J: torque integral against speed change, J = {m.J.value:.4g} kg m^2", fontsize=9)
    ax.set_xlabel("rad/s")
    ax.set_ylabel("mN m s")
    fig.savefig(out / "fig_fits.png", dpi=100)
    plt.close(fig)
    names.append("fig_fits.png")
    fig, ax = plt.subplots(figsize=(8, 3.2), constrained_layout=True)
    t = np.arange(len(stretch_e)) * h
    ax.plot(t, stretch_e, lw=0.5, label="residual w_meas - w_hat")
    ax.plot(t, stretch_ef, lw=1.2, label="low-passed (what the detector evaluates)")
    ax.set_xlabel("s into the stretch")
    ax.set_ylabel("rpm")
    ax.legend(fontsize=8)
    ax.set_title("fault-free closed loop on the identified model", fontsize=9)
    fig.savefig(out / "fig_residual.png", dpi=100)
    plt.close(fig)
    names.append("fig_residual.png")
    return names


def save_recording(out_dir: str, rec: dict, exp) -> Path:
    """Every sample of the experiments (``recording.npz``: t, w, i, v, d, tag; SI units),
    kept before the fits so a failed fit loses nothing."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / "recording.npz"
    np.savez_compressed(p, **rec, R=exp.R.value, R_se=exp.R.se, V0=exp.V0)
    return p


def write(out_dir: str, config_path: str | None, cfg, m: Identified, obs: dict, pi: dict, fdi: dict, limits,
          motor_s: float, exp, stretch, dry_run: bool = False) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    core = _core_section(m, obs, pi, fdi)
    ident = {
        "params": {k: getattr(m, k).value for k in KEYS},
        "intervals": {k: list(getattr(m, k).interval) for k in KEYS},
        "units": UNITS,
        "interval_sigma": fit.Z,
        "derived": {"observer": obs, "controller_pi": pi, "fdi": fdi,
                    "stated": {"current_bandwidth_rad_s": derive.CURRENT_BANDWIDTH,
                               "speed_bandwidth_rad_s": derive.SPEED_BANDWIDTH,
                               "torque_margin": derive.TORQUE_MARGIN,
                               "target_false_alarms_per_hour": fdi["target_false_alarms_per_hour"]}},
        "limits": {"max_current_a": limits.max_current, "max_voltage_v": limits.max_voltage,
                   "max_speed_rpm": limits.max_speed_rpm,
                   "peak_current_a": float(np.max(np.abs(exp.rec.i))),
                   "peak_voltage_v": float(np.max(np.abs(exp.rec.v))),
                   "peak_speed_rpm": float(np.max(np.abs(exp.rec.w))) * RPM_PER_RAD_S},
        "amplifier_offset_v": m.V0,
        "ripple_torque_p99_nm": m.ripple_torque,
        "standstill_current_a": exp.i_R,
        "duration_s": motor_s,
        "samples_lost": int(sum(1 for t in exp.rec.tag if t == "lost")),
    }
    written = []
    p = out / "identification.json"
    p.write_text(json.dumps(ident, indent=1))
    written.append(p)
    if not dry_run:
        p = out / "identified.yaml"
        p.write_text(identified_yaml(config_path, cfg, core))
        written.append(p)
    figs = _figures(out, m, stretch.e_rpm(), stretch.e_f_rpm(), cfg.core.period_s)
    rows = [f"| {k} | {getattr(m, k).value:.6g} | [{getattr(m, k).interval[0]:.6g}, {getattr(m, k).interval[1]:.6g}] "
            f"| {UNITS[k]} |" for k in KEYS]
    lines = [
        "# Commissioning report", "",
        f"`smofc identify`, {datetime.datetime.now().isoformat(timespec='seconds')}: {motor_s:.1f} s of motor time, "
        f"limits {limits.max_current:g} A, {limits.max_voltage:g} V, {limits.max_speed_rpm:g} rpm (peaks reached: "
        f"{ident['limits']['peak_current_a']:.3f} A, {ident['limits']['peak_voltage_v']:.3f} V, "
        f"{ident['limits']['peak_speed_rpm']:.0f} rpm).", "",
        f"| parameter | value | interval (+-{fit.Z:g} standard errors) | unit |", "|---|---|---|---|", *rows, "",
        f"Kt = Kb (SI units: the air gap's power balance). Amplifier offset V0 = {m.V0 * 1e3:+.2f} mV; the torque the "
        f"model leaves at steady speed (belt ripple and the rest), p99: {m.ripple_torque * 1e3:.2f} mN m.", "",
        "## Derived", "",
        f"- Observer (super-twisting): C = {obs['max_unmodelled_accel']:g} rad/s^2 from "
        f"{obs['bound_torque_nm'] * 1e3:.1f} mN m ({derive.TORQUE_MARGIN:g} x the ripple and the intervals of Tc, "
        "B w and Kt i; a persistent load is learnt "
        f"by the observer's load adaptation) over the interval's lowest J; k2 = 4 C = {obs['k2']:g}, k1 = 1.1 x the "
        f"sufficient bound = {obs['k1']:g}.",
        f"- PI cascade for {derive.CURRENT_BANDWIDTH:g} rad/s (current) and {derive.SPEED_BANDWIDTH:g} rad/s (speed): "
        f"kp_i {pi['kp_i']:g} V/A, ki_i {pi['ki_i']:g} V/(A s), kp_w {pi['kp_w']:g} A s/rad, "
        f"ki_w {pi['ki_w']:g} A/rad. "
        "The ITSM law carries the identified J/Kt, B, L, R, Kb; its normalised gains are the design's.",
        f"- Detector: {fdi['stretch_s']:.1f} s of fault-free closed loop; the low-passed residual's spread "
        f"{fdi['residual_filtered_std_rpm']:.3f} rpm, {fdi['residual_filtered_upcrossings_per_s']:.1f} up-crossings/s: "
        f"by Rice's formula it exceeds {fdi['cusum_drift_rpm']:g} rpm once in "
        f"{1 / fdi['target_false_alarms_per_hour']:.0f} h, the CUSUM's allowance (fdi.cusum_drift_rpm). The raw "
        f"residual's level for the same rate: {fdi['raw_level_rpm']:g} rpm.", "",
        f"![fits]({figs[0]})", "", f"![residual]({figs[1]})", "",
    ]
    p = out / "report.md"
    p.write_text("\n".join(lines))
    written.append(p)
    return written
