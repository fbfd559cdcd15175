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
    res = simulate(sc)
    return Outcome(job.key, res.summary, list(res.events), res.signals if job.keep_signals else None, sc.period)


def run_all(jobs: list[Job], label: str, engine: Engine) -> dict[str, Outcome]:
    """Every job, through ``engine`` (smofc/sweep/engine.py: the LocalCluster of every core by
    default, or an existing Dask cluster), keyed by the job's key."""
    return {o.key: o for _, o in engine.map(run_job, jobs, label)}
