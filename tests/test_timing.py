"""The loop's timing histograms (smofc_common.timing): a quantile is the upper edge of
the 10 us bin that holds it, exactly as from the sorted samples, wherever the samples
lie (the walk over block totals must not change a single answer)."""

from __future__ import annotations

import math
import random

import pytest

from smofc_common.timing import BIN_US, BINS, Histogram

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep


def reference(samples: list[float], q: float) -> float:
    """The q-quantile's bin edge from the sorted samples: the smallest bin edge with at
    least q * n samples at or below its bin, us."""
    n = len(samples)
    target = q * n
    if target <= 0:
        return float(BIN_US)
    binned = sorted(min(max(int(s) // BIN_US, 0), BINS - 1) for s in samples)
    k = binned[math.ceil(target) - 1]
    return float((k + 1) * BIN_US)


@pytest.mark.parametrize("where", ["native loop (~300 us)", "guest loop (~8 ms)", "block edges", "beyond 20 ms"])
def test_a_quantile_is_the_bin_of_the_sorted_samples(where):
    rng = random.Random(hash(where) & 0xFFFF)
    draw = {"native loop (~300 us)": lambda: rng.gauss(300, 60),
            "guest loop (~8 ms)": lambda: rng.gauss(8000, 1500),
            "block edges": lambda: rng.choice([995.0, 1000.0, 1005.0, 1999.0, 2000.0, 0.0]),
            "beyond 20 ms": lambda: rng.choice([rng.uniform(0, 30000), 25000.0, -5.0])}[where]
    h = Histogram()
    samples = [draw() for _ in range(5000)]
    for s in samples:
        h.add(s)
    assert h.n == len(samples) and h.max_us == max(samples)
    for q in [0.0, 1e-6, 0.999, 0.9999] + [k / 100 for k in range(1, 101)]:
        assert h.percentile(q) == reference(samples, q), q


def test_an_empty_histogram_answers_0():
    assert Histogram().percentile(0.99) == 0.0
