"""Cython's pure-Python mode on the same modules, for the side-by-side with mypyc (JSON).

The modules mypyc compiles (smofc_common.compiled.MODULES), unchanged, compiled by Cython
(installed here into a temporary directory from the package registry) in a copy of the
tree, then measured as scripts/bench/compiled_core.py measures each path (its --child),
and checked against the behaviour digests (scripts/behaviour_digest.py) of this tree's
interpreted core. Reports the build's wall and CPU seconds too.

Usage: python scripts/bench/cython_core.py [--cython 3.3.0] [--repeat 5] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchout import emit  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
os.environ["SMOFC_CORE"] = "python"  # the copy's modules load as Cython's extensions, not mypyc's build

from smofc_common import compiled  # noqa: E402

_SETUP = """
import sys
from setuptools import setup
from Cython.Build import cythonize
jobs, *paths = sys.argv[1:]
setup(ext_modules=cythonize(paths, language_level=3, quiet=True),
      script_args=["-q", "build_ext", "--inplace", "-j", jobs])
"""


def digest(tree: Path, env: dict) -> dict:
    r = subprocess.run([sys.executable, "scripts/behaviour_digest.py"], cwd=tree, env=env, check=True,
                       capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cython", default="3.3.0", help="the Cython version installed for the run")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="smofc-cython-") as tmp:
        t = Path(tmp)
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--target",
                        str(t / "cy"), f"cython=={a.cython}"], check=True)
        tree = t / "tree"
        for d in ("smofc", "smofc_daemon", "smofc_common", "smofc_protocol", "smofc_localbus", "hw", "scripts",
                  "tests", "configs"):
            shutil.copytree(ROOT / d, tree / d, ignore=shutil.ignore_patterns("__pycache__", "*.so", "node_modules"))
        env = dict(os.environ, SMOFC_CORE="python", PYTHONPATH=f"{t / 'cy'}:{tree}")
        paths = [str(compiled.source_of(m).relative_to(ROOT)) for m in compiled.MODULES]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-c", _SETUP, str(os.cpu_count() or 1), *paths], cwd=tree, env=env,
                       check=True, capture_output=True)
        build_wall = time.monotonic() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        r = subprocess.run([sys.executable, str(ROOT / "scripts/bench/compiled_core.py"), "--child", "--repeat",
                            str(a.repeat)], cwd=tree, env=env, check=True, capture_output=True, text=True)
        cython = json.loads(r.stdout)
        probe = subprocess.run([sys.executable, "-c", "import hw.plant; print(hw.plant.__file__)"], cwd=tree,
                               env=env, check=True, capture_output=True, text=True).stdout.strip()
        res = {
            "cython": a.cython,
            "build_wall_s": round(build_wall, 1),
            "build_cpu_s": round(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, 1),
            "modules_from": probe,
            "cython_pure_python_mode": {"scenarios": cython["scenarios"], "us_per_tick": cython["us_per_tick"]},
            "bit_identical_to_interpreted": digest(tree, env) == digest(ROOT, dict(os.environ, SMOFC_CORE="python")),
        }
    return emit(res, a.out)


if __name__ == "__main__":
    raise SystemExit(main())
