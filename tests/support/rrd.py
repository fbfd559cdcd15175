"""Reading a Rerun recording back: rows and the last sample time per entity."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from smofc_daemon.telemetry.rerun_sink import SCALARS, TRUE_SPEED

#: every per-tick stream of the daemon
STREAMS = list(SCALARS)
__all__ = ["STREAMS", "TRUE_SPEED", "read_rrd"]

def read_rrd(path: Path) -> tuple[Counter, dict]:
    """Rows per entity, and the largest sample_time per entity (s)."""
    from rerun.chunk import RrdReader

    rows, t_max = Counter(), {}
    for ch in RrdReader(str(path)).stream():
        if ch.is_static:  # series styles, not samples
            continue
        e = str(ch.entity_path)
        rows[e] += ch.num_rows
        if "sample_time" in ch.timeline_names:
            col = ch.to_record_batch().column("sample_time").to_numpy()
            t = float(np.max(col.astype("int64"))) / 1e9  # durations are nanoseconds
            t_max[e] = max(t_max.get(e, 0.0), t)
    return rows, t_max
