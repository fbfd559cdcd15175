"""``smofc sweep STUDY.yaml --out DIR``: a parameter / Monte Carlo study on Dask."""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import time
from pathlib import Path

from smofc_common.cli import fail


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a parameter / Monte Carlo study of the simulator on Dask (results.parquet, summary, figures)",
        description="Run every point of a study (axes over any --set key of smofc sim, seeds per point) as one "
                    "Dask task each, on a LocalCluster of this machine's cores or on an existing cluster. Writes "
                    "DIR/results.parquet (one row per run), DIR/summary.json and summary.md (means with 95 %% "
                    "intervals per point), DIR/fig_*.png for one- and two-axis studies, and DIR/runs.jsonl (every "
                    "finished run as it arrives, what --resume reads). Examples: configs/studies/.")
    p.add_argument("study", metavar="STUDY.yaml")
    p.add_argument("--out", default="out/sweep", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://HOST:8786 "
                                                          "(default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: every core)")
    p.add_argument("--serial", action="store_true", help="run in this process, one run after the other (no Dask)")
    p.add_argument("--resume", action="store_true", help="keep the runs DIR already has (by the hash of their "
                                                         "full parameters) and do only the missing ones")
    p.add_argument("--force", action="store_true", help="run points whose observer gains fail their start-up "
                                                        "check (as smofc sim --force)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="how long --scheduler may take to answer (default 10 s)")
    p.set_defaults(func=_run)


class _Stop(Exception):
    pass


#: while a finished run is being filed the stop waits: a run is then either in runs.jsonl
#: and the table or in neither (a SIGTERM between the line's fsync and the store's memory
#: once left a run on disk that the interrupted table lacked). A flag, not a signal mask:
#: Dask's threads would take a masked signal and Python runs the handler here anyway
_filing = {"active": False, "pending": None}
_STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _on_stop(signum, frame):
    name = signal.Signals(signum).name
    if _filing["active"]:
        _filing["pending"] = name
        return
    raise _Stop(name)


@contextlib.contextmanager
def _filing_run():
    _filing["active"] = True
    try:
        yield
    finally:
        _filing["active"] = False
        pending, _filing["pending"] = _filing["pending"], None
        if pending:
            raise _Stop(pending)


def _run(args) -> int:
    from smofc.sweep import task
    from smofc.sweep.engine import Engine, EngineError
    from smofc.sweep.store import STORE, Store
    from smofc.sweep.study import CODE, load_study

    if args.connect_timeout <= 0:
        fail("smofc sweep", f"--connect-timeout: {args.connect_timeout} is out of range (allowed: > 0)")
    engine = Engine(workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                    connect_timeout_s=args.connect_timeout)  # a bad combination: ConfigError, exit 2
    study = load_study(args.study, force=args.force)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        fail("smofc sweep", f"--out: {out} is not a directory")
    if (out / STORE).exists() and not args.resume:
        fail("smofc sweep", f"--out: {out} already holds a study's runs ({out / STORE}); --resume to keep them and "
                            "do only the missing ones, or another --out")
    t0 = time.monotonic()
    stopped, error, store, todo = None, None, None, []
    old = {s: signal.signal(s, _on_stop) for s in _STOPS}
    try:
        engine.__enter__()  # an unreachable scheduler: one line, exit 2, before DIR is touched
        out.mkdir(parents=True, exist_ok=True)
        store = Store(out)
        todo = [r for r in study.runs if r.digest not in store]
        (out / "study.json").write_text(json.dumps(study.plain(), indent=1, default=str))
        where = engine.describe()
        for i, res in engine.map(task.run, todo, study.name, skipped=len(study.runs) - len(todo)):
            if res["digest"] != todo[i].digest:  # a result filed under another run would corrupt the table
                raise EngineError(f"run {todo[i].index}: the engine returned run {res['digest']}'s result")
            if res["code"] != CODE:
                raise EngineError(f"a worker runs other smofc code (its hash {res['code']}, here {CODE}): install "
                                  "the same version on every worker")
            with _filing_run():
                store.add(todo[i], res)
    except (KeyboardInterrupt, _Stop) as exc:
        stopped = str(exc) or "SIGINT"
    except EngineError as exc:
        error = str(exc)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if store is not None:
            store.close()
        engine.close()
    if store is None:  # stopped while the cluster started: nothing was run or written
        fail("smofc sweep", f"interrupted ({stopped}) before the first run", code=1)
    wall = time.monotonic() - t0
    done = write_results(study, store, out)
    n = len(study.runs)
    ran = sum(1 for r in todo if r.digest in store)
    if stopped or error:
        why = f"interrupted ({stopped})" if stopped else error
        sys.stderr.write(f"smofc sweep: {why}: {done} of {n} runs in {out} ({out / 'results.parquet'} has them); "
                         f"--resume does the other {n - done}\n")
        return 1
    print(json.dumps({"out": str(out), "runs": n, "ran": ran, "skipped": n - len(todo), "wall_seconds": round(wall, 3),
                      **where}))
    return 0


def write_results(study, store, out: Path) -> int:
    """The table, the summary and the figures from what the store has; returns how many
    of the study's runs that is."""
    from smofc.sweep.figures import figures
    from smofc.sweep.stats import summarise
    from smofc.sweep.store import table_rows, write_table

    rows = table_rows(study, store)
    write_table(study, rows, out)
    points = summarise(study, rows)
    complete = len(rows) == len(study.runs)
    (out / "summary.json").write_text(json.dumps({"study": study.name, "complete": complete, "runs": len(rows),
                                                  "of": len(study.runs), "points": points}, indent=1, default=str))
    figs = figures(study, points, out) if complete else []
    (out / "summary.md").write_text(summary_md(study, points, figs, complete))
    return len(rows)


def summary_md(study, points: list[dict], figs: list[str], complete: bool) -> str:
    keys = [a.key for a in study.axes]
    lines = [f"# Study {study.name}", "",
             f"Base `{study.base}`, preset `{study.preset}`, {study.duration_s:g} s a run, seeds "
             f"{_seeds(study.seeds)} per point; {len(study.runs)} runs" + ("" if complete else " (incomplete)") + ".",
             "Means over the seeds with Student's 95 % interval; `k/n none`: runs without the value "
             "(e.g. no detection).", "",
             "| " + " | ".join(keys + ["runs"] + list(study.metrics)) + " |",
             "|" + "---|" * (len(keys) + 1 + len(study.metrics))]
    for p in points:
        cells = [f"{p['point'][k]:g}" if isinstance(p["point"][k], float) else str(p["point"][k]) for k in keys]
        cells.append(str(p["runs"]))
        for m in study.metrics:
            s = p["metrics"][m]
            if s.get("mean") is None:
                cells.append(f"none ({p['runs']}/{p['runs']})" if p["runs"] else "-")
                continue
            c = f"{s['mean']:.4g}"
            if s.get("ci95"):
                c += f" [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}]"
            if s.get("missing"):
                c += f" ({s['missing']}/{p['runs']} none)"
            cells.append(c)
        lines.append("| " + " | ".join(cells) + " |")
    lines += [""] + [f"![{f}]({f})" for f in figs]
    return "\n".join(lines) + "\n"


def _seeds(seeds) -> str:
    s = list(seeds)
    return f"{s[0]}..{s[-1]}" if s == list(range(s[0], s[0] + len(s))) else ", ".join(map(str, s))
