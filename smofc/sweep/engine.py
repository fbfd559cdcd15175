"""Where runs go: this process, a Dask LocalCluster, or an existing Dask cluster.

Every study and experiment maps a function over its runs through :class:`Engine`; only
the place differs. The default is a ``dask.distributed`` LocalCluster of one single-
threaded worker process per core (the simulator is pure Python: threads would share one
interpreter lock), bound to 127.0.0.1. ``scheduler="tcp://HOST:8786"`` submits to a cluster
started with Dask's own ``dask scheduler`` / ``dask worker`` commands. Dask reschedules the
runs of a worker that dies; a run that kills every worker it is tried on (Dask's
``allowed-failures``) stops the study with its name.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from smofc_common.config import ConfigError


class EngineError(RuntimeError):
    """A run could not be done (its worker died too often, or it raised)."""


class Progress:
    """``[#####-----] 120/230 label  41 s, 37 s left`` on stderr: redrawn in place on a
    terminal, every 10 % otherwise (a log file gets eleven lines, not thousands)."""

    def __init__(self, total: int, label: str, stream=sys.stderr, skipped: int = 0):
        self.total, self.label, self.stream = total, label, stream
        self.done = 0
        self.tty = stream.isatty()
        self._last_decile = -1
        self.t0 = time.monotonic()
        if skipped:
            stream.write(f"{label}: {skipped} runs already done, {total} to run\n")

    def eta(self) -> float | None:
        """Seconds left at the rate so far (None before the first run is done)."""
        if self.done == 0:
            return None
        return (time.monotonic() - self.t0) / self.done * (self.total - self.done)

    def line(self) -> tuple[str, float]:
        frac = self.done / self.total if self.total else 1.0
        left = self.eta()
        tail = f"{time.monotonic() - self.t0:.0f} s" + ("" if left is None else f", {left:.0f} s left")
        return f"{self.done}/{self.total} {self.label}  {tail}", frac

    def step(self, n: int = 1) -> None:
        self.done += n
        text, frac = self.line()
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            self.stream.write(f"\r[{bar}] {text}\x1b[K" + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            self.stream.write(text + "\n")
            self.stream.flush()


class Engine:
    """``with Engine(workers=2) as eng: for i, result in eng.map(fn, items, "label"): ...``

    ``serial``: in this process, one run after the other (the reference the cluster's
    results are compared with). ``workers``: the LocalCluster's processes (default: the
    cores). ``scheduler``: an existing cluster's address; an address that does not answer
    within ``connect_timeout_s`` is a ConfigError (one line, exit 2)."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None, serial: bool = False,
                 connect_timeout_s: float = 10.0):
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers: {workers} is out of range (allowed: >= 1)")
        if scheduler is not None and (workers is not None or serial):
            raise ConfigError(f"--scheduler: {scheduler!r} is not allowed with a worker count or --serial "
                              "(an existing cluster has its own workers)")
        self.serial, self.scheduler = serial, scheduler
        self.workers = workers or os.cpu_count() or 1
        self.connect_timeout_s = connect_timeout_s
        self.client = self.cluster = None

    # -- life cycle -------------------------------------------------------------------
    def __enter__(self) -> "Engine":
        if self.serial:
            return self
        from distributed import Client, LocalCluster

        # Dask's INFO lines (every worker and connection) would bury the progress bar; a
        # worker lost or a task retried is a WARNING and still shows
        logging.getLogger("distributed").setLevel(logging.WARNING)
        if self.scheduler is not None:
            self.client = _connect(self.scheduler, self.connect_timeout_s)
        else:
            import dask

            # the workers' statistical profiler samples the running task's stack every 10 ms
            # for a dashboard this cluster does not serve: off (scripts/bench/sweep_scaling.py)
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def describe(self) -> dict:
        """Where the runs went (for the results' provenance)."""
        if self.serial:
            return {"engine": "serial", "workers": 1}
        if self.scheduler is not None:
            n = len(self.client.scheduler_info().get("workers", {})) if self.client else None
            return {"engine": "dask", "scheduler": self.scheduler, "workers": n}
        return {"engine": "dask-local", "workers": self.workers}

    # -- work -------------------------------------------------------------------------
    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], label: str, progress: bool = True,
            skipped: int = 0, size: Callable[[Any], int] | None = None) -> Iterator[tuple[int, Any]]:
        """``(index, fn(item))`` as the runs finish (in any order). A generator: leaving
        it early (an interruption) cancels what has not run. ``size(item)``: the runs an
        item holds (a batch of them), what the progress bar counts (default 1 each)."""
        items = list(items)
        weigh = size or (lambda item: 1)
        bar = Progress(sum(weigh(x) for x in items), label, skipped=skipped) if progress else None
        if self.serial:
            for i, item in enumerate(items):
                try:
                    result = fn(item)
                except Exception as exc:  # noqa: BLE001 - named and passed on as the study's failure
                    raise EngineError(f"{label}: run {i} raised {type(exc).__name__}: {exc}") from exc
                yield i, result
                if bar:
                    bar.step(weigh(item))
            return
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        if self.client is None:
            raise RuntimeError("Engine.map outside 'with Engine(...)'")
        futures = self.client.map(fn, items, pure=False, key=[f"{label}-{i}-{os.getpid()}-{time.monotonic_ns()}"
                                                               for i in range(len(items))])
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                try:
                    result = fut.result()
                except KilledWorker as exc:
                    raise EngineError(
                        f"{label}: run {index[fut.key]} killed every worker it was tried on ({exc})"
                    ) from None
                except Exception as exc:  # noqa: BLE001 - the run's own error, re-raised by Dask here
                    raise EngineError(f"{label}: run {index[fut.key]} raised {type(exc).__name__}: {exc}") from exc
                yield index[fut.key], result
                fut.release()
                if bar:
                    bar.step(weigh(items[index[fut.key]]))
        finally:
            pending = [f for f in futures if not f.done()]
            if pending and self.client is not None:
                self.client.cancel(pending)


def _connect(address: str, timeout_s: float):
    """A Client on ``address``, or one line saying why not."""
    from distributed import Client

    if ":" not in address:
        raise ConfigError(f"--scheduler: {address!r} is not allowed (allowed: an address like tcp://HOST:8786)")
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(
            f"--scheduler: {address} does not answer within {timeout_s:g} s "
            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no reply'})"
        ) from None
    except ValueError as exc:
        raise ConfigError(
            f"--scheduler: {address!r} is not allowed ({exc}; allowed: an address like tcp://HOST:8786)"
        ) from None
    if not client.scheduler_info().get("workers"):
        # the runs wait in the scheduler until a worker joins: say so, or it looks like a hang
        sys.stderr.write(f"smofc: the scheduler at {address} has no workers yet; the runs start when one joins "
                         f"(dask worker {address} --nthreads 1)\n")
    return client
