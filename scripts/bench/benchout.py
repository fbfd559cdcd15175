"""What the guest benchmarks end with: their JSON printed, and written to ``--out``."""

from __future__ import annotations

import json
import os
from pathlib import Path


def emit(result: dict, out: str | None) -> int:
    """Print ``result`` as JSON; also write it to ``out`` ($VARS expanded: the guest's
    ``$SMOFC_VM_OUT``) when given. Returns 0, the benchmark's exit code."""
    text = json.dumps(result, indent=2)
    print(text)
    if out:
        Path(os.path.expandvars(out)).write_text(text + "\n")
    return 0

