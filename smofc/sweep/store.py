"""Finished runs on disk, and the study's table.

``DIR/runs.jsonl`` gets one line per finished run, written and flushed to the disk as it
arrives, keyed by the run's hash: an interrupted study (Ctrl-C, SIGTERM, a crash, the
machine going down) keeps every run that finished, and ``--resume`` reads them back. The
last line of a study killed while writing it may be cut short: it is skipped and counted,
and that run is simply done again.

``DIR/results.parquet`` is made from the store for the study's runs, in the study's order
(axes in the file's order, seeds innermost), whatever order the runs finished in: a
column per axis named by its key, ``seed``, every summary key, ``events`` (JSON),
``run_seconds`` and ``run_hash``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from smofc.sim.lockstep import SUMMARY_KEYS
from smofc.sweep.study import RunSpec, Study

STORE = "runs.jsonl"
TABLE = "results.parquet"

_TYPES = {"scenario": "string", "fault_kind": "string", "finite": "bool_", "detections": "int64",
          "readmissions": "int64", "false_alarms": "int64"}  # pyarrow type factories; the rest float64


class Store:
    """The append-only record of finished runs in ``out``."""

    def __init__(self, out: Path):
        self.path = out / STORE
        self.rows: dict[str, dict] = {}
        self.lines = 0  #: lines read or written (a run done twice would show here)
        self.cut = 0  #: lines that could not be read (an interrupted write)
        if self.path.exists():
            with open(self.path) as f:
                for text in f:
                    try:
                        row = json.loads(text)
                        self.rows[row["digest"]] = row
                        self.lines += 1
                    except (json.JSONDecodeError, KeyError, TypeError):
                        self.cut += 1
        self._f = None

    def __contains__(self, digest: str) -> bool:
        return digest in self.rows

    def add(self, spec: RunSpec, result: dict) -> None:
        row = {"digest": spec.digest, "index": spec.index, "point": [list(p) for p in spec.point],
               "seed": spec.seed, **{k: v for k, v in result.items() if k != "digest"}}
        if self._f is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a")
            if self.cut:  # a cut line has no newline: the next one must not join it
                self._f.write("\n")
        self._f.write(json.dumps(row) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows[spec.digest] = row
        self.lines += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def table_rows(study: Study, store: Store) -> list[dict]:
    """The study's finished runs as table rows, in the study's order."""
    rows = []
    for spec in study.runs:
        got = store.rows.get(spec.digest)
        if got is None:
            continue
        row = {k: v for k, v in spec.point}
        row["seed"] = spec.seed
        row.update({k: got["summary"].get(k) for k in SUMMARY_KEYS})
        row["events"] = got["events"]
        row["run_seconds"] = got["run_seconds"]
        row["run_hash"] = spec.digest
        rows.append(row)
    return rows


def write_table(study: Study, rows: list[dict], out: Path) -> Path:
    """``out/results.parquet`` (written beside, then renamed: a reader never sees half)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols: dict[str, pa.Array] = {}
    for a in study.axes:
        cols[a.key] = pa.array([r[a.key] for r in rows])
    cols["seed"] = pa.array([r["seed"] for r in rows], pa.int64())
    for k in SUMMARY_KEYS:
        cols[k] = pa.array([r[k] for r in rows], getattr(pa, _TYPES.get(k, "float64"))())
    cols["events"] = pa.array([r["events"] for r in rows], pa.string())
    cols["run_seconds"] = pa.array([r["run_seconds"] for r in rows], pa.float64())
    cols["run_hash"] = pa.array([r["run_hash"] for r in rows], pa.string())
    table = pa.table(cols)
    path = out / TABLE
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
