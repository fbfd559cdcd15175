"""A study's figures (matplotlib, Agg): one axis, each metric's mean against it with its
95 % interval; two axes, a heat map per metric with the means written in. Studies of
three or more axes get none (the table has everything; slice it)."""

from __future__ import annotations

import math
from pathlib import Path

from smofc.experiments.figures import pyplot
from smofc.sweep.study import Study


def _label(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def figures(study: Study, points: list[dict], out: Path) -> list[str]:
    """The PNG files written in ``out`` (names relative to it)."""
    if not study.axes or len(study.axes) > 2:
        return []
    plt = pyplot()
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


def _series(xs, entries, m: str):
    """x, mean and the interval's two arms of ``m`` at each point that has a mean."""
    mx, my, lo, hi = [], [], [], []
    for x, p in zip(xs, entries):
        s = p["metrics"][m]
        if s.get("mean") is None:
            continue
        ci = s.get("ci95") or [s["mean"], s["mean"]]
        mx.append(x)
        my.append(s["mean"])
        lo.append(s["mean"] - ci[0])
        hi.append(ci[1] - s["mean"])
    return mx, my, [lo, hi]


def _title(study: Study, m: str, interval: bool = True) -> str:
    return f"{study.name}: {m} ({len(study.seeds)} seeds a point, mean" + (" and 95 % interval)" if interval else ")")


def _one_axis(plt, study: Study, points: list[dict], m: str):
    ax_key = study.axes[0].key
    vals = list(study.axes[0].values)
    xs = vals if _numeric(vals) else list(range(len(vals)))
    fig, ax = plt.subplots(figsize=(6.4, 3.8), layout="constrained")
    mx, my, err = _series(xs, points, m)
    notes = [(x, p["metrics"][m]["mean"], f"{p['metrics'][m]['missing']}/{p['runs']} none")
             for x, p in zip(xs, points) if p["metrics"][m].get("missing") and p["metrics"][m].get("mean") is not None]
    ax.errorbar(mx, my, yerr=err, marker="o", capsize=3, lw=1.2)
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
        row = [p for p in points if p["point"][a.key] == va]  # in the second axis's order (study order)
        mx, my, err = _series(xs, row, m)
        ax2.errorbar(mx, my, yerr=err, marker="o", ms=3, capsize=2, lw=1.0, label=f"{a.key} = {_label(va)}")
    if not _numeric(b.values):
        ax2.set_xticks(xs, [_label(v) for v in b.values])
    ax2.set_xlabel(b.key)
    ax2.set_ylabel(m)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(_title(study, m), fontsize=9)
    return fig
