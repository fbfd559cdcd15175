"""What the guest benchmarks end with: their JSON printed, and written to ``--out``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build_c(source: str, tmp: Path, libs: tuple[str, ...] = ()) -> Path:
    """Compile ``scripts/bench/<source>`` with gcc -O2 into ``tmp`` (gcc installed from
    Debian if missing); the executable's path."""
    if shutil.which("gcc") is None:
        subprocess.run(["apt-get", "install", "-y", "-qq", "gcc"], check=False, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    exe = tmp / Path(source).stem
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(HERE / source), *libs], check=True)
    return exe


def _rel(arg: str) -> str:
    """A path under the tree as the tree names it (scripts/bench/x.py, not /abs/.../x.py)."""
    try:
        return str(Path(arg).resolve().relative_to(HERE.parents[1]))
    except ValueError:
        return arg


def emit(result: dict, out: str | None) -> int:
    """Print ``result`` as JSON; also write it to ``out`` ($VARS expanded: the guest's
    ``$SMOFC_VM_OUT``) when given. Returns 0, the benchmark's exit code."""
    # the command that made it, first: a result says how to reproduce it
    result = {"command": " ".join(["python", *[_rel(a) for a in sys.argv]]), **result}
    text = json.dumps(result, indent=2)
    print(text)
    if out:
        Path(os.path.expandvars(out)).write_text(text + "\n")
    return 0

