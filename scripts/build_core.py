"""Compile the control core and the plant side with mypyc into build/compiled/.

The modules are smofc_common.compiled.MODULES, this tree's own Python: mypyc type-checks
them and turns each into a C extension of the same name (one shared library for the
group, so that their calls to each other are C calls). The build records the sha256 of
every source it compiled; a process runs it only while those are the files in the tree
(smofc_common/compiled.py). Nothing is built when the build is already fresh.

Needs mypy (it ships mypyc; the project's test extra installs it), a C compiler and
Python's headers. Usage: python scripts/build_core.py [--force] [--jobs N]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ["SMOFC_CORE"] = "python"  # what is built is not run here (nor warned of as stale)

from smofc_common import compiled as C  # noqa: E402  (the tree's, not an installed copy)

#: runs in a fresh interpreter from the tree's root (mypy resolves the packages from
#: there): mypycify turns the sources into C, setuptools compiles and links them
_SETUP = """
import sys
from setuptools import setup
from mypyc.build import mypycify
out, tmp, jobs, group, *paths = sys.argv[1:]
setup(name=group, ext_modules=mypycify(paths, opt_level="3", group_name=group, target_dir=tmp + "/c"),
      script_args=["-q", "build_ext", "--build-lib", out, "--build-temp", tmp + "/o", "--parallel", jobs])
"""


def build(jobs: int) -> float:
    """Build into a fresh directory, then put it in place of the old one; seconds taken."""
    t0 = time.perf_counter()
    sources = {m: C.digest(C.source_of(m)) for m in C.MODULES}
    C.BUILD_DIR.parent.mkdir(parents=True, exist_ok=True)
    new = Path(tempfile.mkdtemp(prefix="compiled.", dir=C.BUILD_DIR.parent))
    # mkdtemp makes it the builder's alone (0700): the build is for every user of the tree,
    # as the sources are (another user's process would fail to read it)
    new.chmod(0o755)
    with tempfile.TemporaryDirectory(prefix="mypyc.", dir=C.BUILD_DIR.parent) as tmp:
        paths = [str(C.source_of(m).relative_to(ROOT)) for m in C.MODULES]
        env = dict(os.environ, SMOFC_CORE="python")
        r = subprocess.run([sys.executable, "-c", _SETUP, str(new), tmp, str(jobs), C.GROUP, *paths],
                           cwd=ROOT, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            shutil.rmtree(new, ignore_errors=True)
            sys.stderr.write(r.stdout[-4000:] + r.stderr[-4000:])
            raise SystemExit(f"scripts/build_core.py: mypyc failed (exit {r.returncode}); the interpreted core runs")
    group = new / "group"
    group.mkdir()
    for lib in new.glob(f"{C.GROUP}__mypyc*"):
        lib.rename(group / lib.name)
    (new / "manifest.json").write_text(json.dumps({
        "sources": sources, "ext_suffix": sysconfig.get_config_var("EXT_SUFFIX"),
        "built": time.strftime("%Y-%m-%d %H:%M:%S"), "python": sys.version.split()[0],
    }, indent=2) + "\n")
    old = C.BUILD_DIR.with_name("compiled.old")
    shutil.rmtree(old, ignore_errors=True)
    if C.BUILD_DIR.exists():
        C.BUILD_DIR.rename(old)
    new.rename(C.BUILD_DIR)
    shutil.rmtree(old, ignore_errors=True)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even when the build is fresh")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="C files compiled at once")
    a = ap.parse_args()
    why = C.check()
    if not why and not a.force:
        print(f"the compiled core is up to date ({C.BUILD_DIR.relative_to(ROOT)})")
        return 0
    took = build(a.jobs)
    print(f"compiled {len(C.MODULES)} modules with mypyc in {took:.0f} s ({C.BUILD_DIR.relative_to(ROOT)}; "
          f"was: {why or 'fresh, --force'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
