"""The report's figures (matplotlib, Agg): laid out like the paper's — speeds above the
residual with its threshold, switching instants marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COL = {
    "ref": "0.45",
    "meas": "tab:blue",
    "true": "tab:green",
    "hat": "tab:red",
    "res": "tab:purple",
    "thr": "tab:orange",
}


def pyplot():
    """matplotlib.pyplot on the Agg backend (no screen): every figure of smofc/ draws with it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _switches(ax, events):
    """The switching instants over the panel's height: detections red, the way back green,
    drawn in the events' order. One collection, not a line an event (the intermittent and
    4 rpm runs have hundreds: an axvline each was a sixth of the paper experiment's time)."""
    if events:
        ax.vlines([e.t for e in events], 0.0, 1.0, transform=ax.get_xaxis_transform(), lw=0.8, linestyles="--",
                  alpha=0.7, colors=["tab:red" if e.kind == "detection" else "tab:green" for e in events])


def _speed(ax, o, title, truth=True):
    s = o.signals
    ax.plot(s["t"], s["w_ref"], color=COL["ref"], lw=1.2, label="reference")
    ax.plot(s["t"], s["w_meas"], color=COL["meas"], lw=0.6, label="measured")
    if truth:
        ax.plot(s["t"], s["w_true"], color=COL["true"], lw=0.9, label="true")
    ax.plot(s["t"], s["w_hat"], color=COL["hat"], lw=0.7, label="estimated")
    _switches(ax, o.events)
    ax.set_ylabel("speed (rpm)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def _residual(ax, o):
    s = o.signals
    ax.plot(s["t"], s["residual"], color=COL["res"], lw=0.6, label="residual")
    ax.plot(s["t"], s["threshold"], color=COL["thr"], lw=1.2, label="threshold")
    _switches(ax, o.events)
    top = max(3.0 * float(np.max(s["threshold"])), 1.0)
    ax.set_ylim(0, top)
    ax.set_ylabel("residual (rpm)")
    ax.grid(alpha=0.3)


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path.name


def pair(out: Path, name: str, cases: list[tuple[str, object]], current: bool = False, ylim=None) -> str:
    """Columns of speed-over-residual (and current) panels, one per case."""
    plt = pyplot()
    rows = 3 if current else 2
    fig, axes = plt.subplots(rows, len(cases), figsize=(4.2 * len(cases) + 0.6, 2.4 * rows + 0.4), sharex="col",
                             squeeze=False)
    for j, (title, o) in enumerate(cases):
        _speed(axes[0][j], o, title)
        if ylim:
            axes[0][j].set_ylim(*ylim)
        _residual(axes[1][j], o)
        if current:
            s = o.signals
            axes[2][j].plot(s["t"], s["i_ref"], color=COL["ref"], lw=1.0, label="i_ref")
            axes[2][j].plot(s["t"], s["i"], color=COL["meas"], lw=0.6, label="i")
            _switches(axes[2][j], o.events)
            axes[2][j].set_ylabel("current (A)")
            axes[2][j].grid(alpha=0.3)
        axes[-1][j].set_xlabel("t (s)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    axes[1][0].legend(fontsize=7, loc="upper left")
    if current:
        axes[2][0].legend(fontsize=7, loc="upper right")
    return _save(fig, out / name)


def controllers(out: Path, exps: dict) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    for ax, scen in zip(axes, ("abrupt", "incipient")):
        for kind, c in (("itsm", "tab:red"), ("pi", "tab:blue"), ("smc", "tab:gray")):
            o = exps[f"ctrl/{scen}/{kind}"]
            s = o.signals
            t = np.asarray(s["t"])
            ax.plot(t, np.asarray(s["w_true"]) - np.asarray(s["w_ref"]), color=c, lw=0.8, label=kind.upper())
        ax.set_title(f"{scen}: true speed - reference", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("rpm")
        ax.set_ylim(-15, 15)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, out / "fig6_controllers.png")


def delay(out: Path, delays: list, fits: dict, paper_fit: dict) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    sf = np.linspace(0.3, 1.3, 101)
    ax.plot(sf, paper_fit["a"] * sf ** 2 + paper_fit["b"] * sf + paper_fit["c"], color="k", lw=1.5,
            label="paper: -0.506 Sf² - 2.345 Sf + 4.871")
    for det, c in (("paper", "tab:blue"), ("cusum", "tab:red")):
        rs = [r for r in delays if r["detector"] == det]
        x = [r["slope"] for r in rs]
        ax.errorbar(x, [r["mean_s"] for r in rs], yerr=[r["std_s"] for r in rs], fmt="o", color=c, ms=4, capsize=3,
                    label=f"ours, {'threshold (paper detector)' if det == 'paper' else 'CUSUM'}: mean ± std")
        f = fits[det]
        ax.plot(sf, f["a"] * sf ** 2 + f["b"] * sf + f["c"], color=c, lw=1.0, ls="--",
                label=f"fit {f['a']:.3f} Sf² {f['b']:+.3f} Sf {f['c']:+.3f}")
    ax.set_xlabel("fault slope Sf (1/s)")
    ax.set_ylabel("detection delay Dd (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out / "fig7_delay_vs_slope.png")


def draw_all(out: Path, exps: dict, delays: list, fits: dict, paper_fit: dict, u: float) -> dict:
    e = exps
    return {
        "abrupt": pair(
            out, "fig1_abrupt.png", [("abrupt disconnection at 10 s on the ramp", e["abrupt"])], current=True
        ),
        "incipient": pair(
            out,
            "fig2_incipient.png",
            [
                (f"Sf 0.3, U {u:.2f}, 8 rpm", e["incipient_thr8"]),
                ("12 rpm", e["incipient_thr12"]),
                ("4 rpm, paper policy", e["incipient_thr4"]),
                ("4 rpm, robust policy", e["incipient_thr4_robust"]),
                ("8 rpm, noisy sensor 2 rpm RMS", e["incipient_noisy"]),
            ],
            ylim=(60, 130),
        ),
        "resistance": pair(
            out,
            "fig3_resistance.png",
            [("Sf 0.7, R +20 %, fixed model", e["r120_fixed"]), ("same, online R (RLS)", e["r120_rls"])],
            ylim=(60, 130),
        ),
        "intermittent": pair(out, "fig4_intermittent.png", [("intermittent faults", e["intermittent"])]),
        "reversal": pair(out, "fig5_reversal.png", [("reversal ±500 rpm", e["reversal"])], current=True),
        "controllers": controllers(out, e),
        "delay": delay(out, delays, fits, paper_fit),
        "drift": pair(
            out,
            "fig8_drift.png",
            [("R +30 % over 60 s, fixed model", e["drift_fixed"]), ("same, online R (RLS)", e["drift_rls"])],
            ylim=(60, 130),
        ),
    }
