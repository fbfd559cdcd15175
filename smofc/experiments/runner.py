"""The experiments' lockstep jobs, run through the sweep engine (Dask), with its progress bar."""

from __future__ import annotations

from dataclasses import dataclass, field

from smofc.sim.scenario import set_key
from smofc.sweep.engine import Engine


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
    res = simulate(sc, signals=job.keep_signals)
    return Outcome(job.key, res.summary, list(res.events), res.signals if job.keep_signals else None, sc.period)


#: tasks per worker a list of jobs is cut into (below that many jobs, a task each)
BATCHES_PER_WORKER = 32


def run_jobs(jobs: list[Job]) -> list[Outcome]:
    """A batch of jobs, one after the other (one task of the engine)."""
    return [run_job(j) for j in jobs]


def batches(jobs: list[Job], workers: int) -> list[list[Job]]:
    """``jobs`` dealt into at most ``BATCHES_PER_WORKER`` batches a worker, round-robin:
    a compiled run takes 10-50 ms, near the few ms a Dask task costs its scheduler and
    client on the same two cores; dealt, not cut in runs of neighbours, each batch holds
    the same mix of long and short runs (the grid's warming windings come together), so
    the last to finish are no longer than the rest."""
    n = max(1, min(len(jobs), workers * BATCHES_PER_WORKER))
    return [b for b in (jobs[k::n] for k in range(n)) if b]


def run_all(jobs: list[Job], label: str, engine: Engine) -> dict[str, Outcome]:
    """Every job, through ``engine`` (smofc/sweep/engine.py: the LocalCluster of every core by
    default, or an existing Dask cluster) in :func:`batches`, keyed by the job's key."""
    out: dict[str, Outcome] = {}
    for _, outcomes in engine.map(run_jobs, batches(jobs, engine.workers), label, size=len):
        out.update((o.key, o) for o in outcomes)
    return out
