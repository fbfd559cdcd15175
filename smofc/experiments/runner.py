"""Run lockstep jobs on every core, with a progress bar on stderr."""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from smofc.sim.scenario import set_key


@dataclass(frozen=True)
class Job:
    """One lockstep run: a built-in scenario with dotted-key overrides."""

    key: str
    scenario: str
    sets: tuple[tuple[str, str], ...] = ()
    keep_signals: bool = False  #: return the signals (for figures and recordings)
    preset: str = "robust"  #: core preset (smofc_daemon/core/presets.py), applied before ``sets``

    def build(self):
        from smofc.sim.scenario import load_scenario

        sc = load_scenario(self.scenario, preset=self.preset)
        for k, v in self.sets:
            sc = set_key(sc, k, v)
        sc.validate("")
        return sc


@dataclass
class Outcome:
    key: str
    summary: dict
    events: list = field(default_factory=list)
    signals: dict | None = None
    period: float = 0.002


def run_job(job: Job) -> Outcome:
    from smofc.sim.lockstep import simulate

    sc = job.build()
    res = simulate(sc)
    return Outcome(job.key, res.summary, list(res.events), res.signals if job.keep_signals else None, sc.period)


class Progress:
    """``[#####-----] 120/230 label``: redrawn in place on a terminal, every 10 % otherwise."""

    def __init__(self, total: int, label: str, stream=sys.stderr):
        self.total, self.label, self.stream = max(total, 1), label, stream
        self.done = 0
        self.tty = stream.isatty()
        self._last_decile = -1
        self.t0 = time.monotonic()

    def step(self, n: int = 1) -> None:
        self.done += n
        frac = self.done / self.total
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            self.stream.write(f"\r[{bar}] {self.done}/{self.total} {self.label} {time.monotonic() - self.t0:5.1f} s")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            self.stream.write(f"{self.label}: {self.done}/{self.total} ({time.monotonic() - self.t0:.1f} s)\n")
            self.stream.flush()


def run_all(jobs: list[Job], label: str, workers: int | None = None) -> dict[str, Outcome]:
    """Every job, in parallel on ``workers`` processes (default: all cores)."""
    workers = workers or os.cpu_count() or 1
    bar = Progress(len(jobs), label)
    out: dict[str, Outcome] = {}
    if workers == 1:
        for j in jobs:
            out[j.key] = run_job(j)
            bar.step()
        return out
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futs = {ex.submit(run_job, j): j.key for j in jobs}
        for f in as_completed(futs):
            o = f.result()
            out[o.key] = o
            bar.step()
    return out
