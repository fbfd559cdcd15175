"""A study's figures (matplotlib, Agg): one axis, each metric's mean against it with its
95 % interval; two axes, a heat map per metric with the means written in. Studies of
three or more axes get none (the table has everything; slice it)."""

from __future__ import annotations

import math
from pathlib import Path

from smofc.sweep.study import Study


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def figures(study: Study, points: list[dict], out: Path) -> list[str]:
    """The PNG files written in ``out`` (names relative to it)."""
    if not study.axes or len(study.axes) > 2:
        return []
    plt = _plt()
    files = []
    for m in study.metrics:
        if len(study.axes) == 1:
            fig = _one_axis(plt, study, points, m)
        else:
            fig = _two_axes(plt, study, points, m)
        name = f"fig_{m}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files


def _title(study: Study, m: str, interval: bool = True) -> str:
    return f"{study.name}: {m} ({len(study.seeds)} seeds a point, mean" + (" and 95 % interval)" if interval else ")")


def _one_axis(plt, study: Study, points: list[dict], m: str):
    ax_key = study.axes[0].key
    vals = list(study.axes[0].values)
    xs = vals if _numeric(vals) else list(range(len(vals)))
    fig, ax = plt.subplots(figsize=(6.4, 3.8), layout="constrained")
    mx, my, lo, hi, notes = [], [], [], [], []
    for x, p in zip(xs, points):
        s = p["metrics"][m]
        if s.get("mean") is None:
            continue
        mx.append(x)
        my.append(s["mean"])
        ci = s.get("ci95") or [s["mean"], s["mean"]]
        lo.append(s["mean"] - ci[0])
        hi.append(ci[1] - s["mean"])
        if s.get("missing"):
            notes.append((x, s["mean"], f"{s['missing']}/{p['runs']} none"))
    ax.errorbar(mx, my, yerr=[lo, hi], marker="o", capsize=3, lw=1.2)
    for x, y, t in notes:
        ax.annotate(t, (x, y), textcoords="offset points", xytext=(4, 6), fontsize=7, color="tab:red")
    if not _numeric(vals):
        ax.set_xticks(xs, [_label(v) for v in vals])
    ax.set_xlabel(ax_key)
    ax.set_ylabel(m)
    ax.set_title(_title(study, m), fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def _two_axes(plt, study: Study, points: list[dict], m: str):
    """Left: the means as a heat map (first axis across, second up). Right: the metric
    over the second axis, one line per value of the first, with 95 % intervals (the
    paper's Fig. 13 is this panel for threshold x slope)."""
    a, b = study.axes
    grid = [[math.nan] * len(a.values) for _ in b.values]
    text = [[""] * len(a.values) for _ in b.values]
    for p in points:
        i, j = a.values.index(p["point"][a.key]), b.values.index(p["point"][b.key])
        s = p["metrics"][m]
        if s.get("mean") is not None:
            grid[j][i] = s["mean"]
            text[j][i] = f"{s['mean']:.3g}" + (f"\n{s['missing']}/{p['runs']} none" if s.get("missing") else "")
        elif p["runs"]:
            text[j][i] = "none"
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(1.1 * len(a.values) + 8.0, 0.6 * len(b.values) + 2.6),
                                  layout="constrained", gridspec_kw={"width_ratios": [1.0 + 0.25 * len(a.values), 4.0]})
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    for j, row in enumerate(text):
        for i, t in enumerate(row):
            # viridis runs dark to light: black writing on the light end and on empty cells
            light = math.isnan(grid[j][i]) or im.norm(grid[j][i]) > 0.6
            ax.text(i, j, t, ha="center", va="center", fontsize=7, color="k" if light else "w")
    ax.set_xticks(range(len(a.values)), [_label(v) for v in a.values])
    ax.set_yticks(range(len(b.values)), [_label(v) for v in b.values])
    ax.set_xlabel(a.key)
    ax.set_ylabel(b.key)
    fig.colorbar(im, ax=ax, label=m)

    xs = list(b.values) if _numeric(b.values) else list(range(len(b.values)))
    for va in a.values:
        mx, my, lo, hi = [], [], [], []
        for x, vb in zip(xs, b.values):
            p = next(q for q in points if q["point"][a.key] == va and q["point"][b.key] == vb)
            s = p["metrics"][m]
            if s.get("mean") is None:
                continue
            ci = s.get("ci95") or [s["mean"], s["mean"]]
            mx.append(x)
            my.append(s["mean"])
            lo.append(s["mean"] - ci[0])
            hi.append(ci[1] - s["mean"])
        ax2.errorbar(mx, my, yerr=[lo, hi], marker="o", ms=3, capsize=2, lw=1.0, label=f"{a.key} = {_label(va)}")
    if not _numeric(b.values):
        ax2.set_xticks(xs, [_label(v) for v in b.values])
    ax2.set_xlabel(b.key)
    ax2.set_ylabel(m)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(_title(study, m), fontsize=9)
    return fig
