"""Per point of a study: the mean of each metric over its seeds with a 95 % confidence
interval (Student's t: the seeds are independent runs, their number small), and for a
metric that a run may lack (a detection delay when nothing was detected) how many runs
have it, with Wilson's interval on that fraction."""

from __future__ import annotations

import math
from collections import defaultdict

from smofc.sweep.study import METRIC_KEYS, Study

#: Student's t, two-sided 95 % (the 0.975 quantile), degrees of freedom 1..30
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)
_Z975 = 1.959964


def t975(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` degrees of freedom (table to 30, then
    the Cornish-Fisher expansion in 1/df: within 1e-4 of the exact value there)."""
    if df < 1:
        raise ValueError("df >= 1")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return (z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)
            + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * df ** 3))


def mean_ci(xs: list[float]) -> dict:
    """n, mean, standard deviation and the 95 % interval of the mean."""
    n = len(xs)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci95": None}
    m = math.fsum(xs) / n
    if n == 1:
        return {"n": 1, "mean": m, "std": None, "ci95": None}
    sd = math.sqrt(math.fsum((x - m) ** 2 for x in xs) / (n - 1))
    h = t975(n - 1) * sd / math.sqrt(n)
    return {"n": n, "mean": m, "std": sd, "ci95": [m - h, m + h]}


def wilson(k: int, n: int) -> list[float] | None:
    """Wilson's 95 % interval of a fraction k / n (sound at 0 and n, unlike +-1.96 sigma)."""
    if n == 0:
        return None
    z = _Z975
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, c - h), min(1.0, c + h)]


def poisson_upper(n: int, hours: float, conf: float = 0.95) -> float:
    """One-sided upper bound of a Poisson rate with ``n`` events in ``hours`` (per hour)."""
    def cdf(mu: float) -> float:  # P(X <= n), in logs (exp(-mu) underflows past mu ~ 745)
        if mu <= 0.0:
            return 1.0
        return sum(math.exp(k * math.log(mu) - mu - math.lgamma(k + 1)) for k in range(n + 1))

    lo, hi = 0.0, 10.0 * (n + 3)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) > 1.0 - conf else (lo, mid)
    return hi / hours


def summarise(study: Study, rows: list[dict]) -> list[dict]:
    """One entry per point of the study (in its order) with the rows it has so far."""
    by_point: dict[tuple, list[dict]] = defaultdict(list)
    keys = [a.key for a in study.axes]
    for r in rows:
        by_point[tuple(r[k] for k in keys)].append(r)
    out = []
    for point in study.points:
        vals = tuple(v for _, v in point)
        rs = by_point.get(vals, [])
        entry = {"point": dict(point), "runs": len(rs), "seeds": [r["seed"] for r in rs], "metrics": {}}
        for m in METRIC_KEYS:
            xs = [r[m] for r in rs if r[m] is not None]
            if m == "finite":
                entry["metrics"][m] = {"n": len(rs), "fraction": (sum(map(bool, xs)) / len(rs)) if rs else None}
                continue
            s = mean_ci([float(x) for x in xs])
            if len(xs) < len(rs):  # e.g. no detection in some runs: the mean is over those that have one
                s["missing"] = len(rs) - len(xs)
                s["present_fraction"] = len(xs) / len(rs)
                s["present_ci95"] = wilson(len(xs), len(rs))
            entry["metrics"][m] = s
        out.append(entry)
    return out
