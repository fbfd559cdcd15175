"""The compiled core: which implementation of the core and the plant a process runs.

The control core (``smofc_daemon.core``), the drive's plant side (``hw.plant``,
``hw.noise``, ``hw.sensors``, ``hw.faults``, ``hw.drive_io``), the drive node's logic
(``hw.drive``, ``hw.sync_clock``, ``hw.drive_shell``), the daemon's controller nodes
and their supervision (``smofc_daemon.daemon.node``, ``.axes``, ``.supervision``), the
real-time frame path (``smofc_common.frameio``, ``smofc_localbus.links``) and its timing
histograms (``smofc_common.timing``), the DBC's encoders and decoders (``smofc_protocol.layouts``), the units and the
simulator's loop and summary (``smofc.sim.steps``, ``smofc.sim.summary``): :data:`MODULES`,
one source, this tree's Python. ``scripts/build_core.py`` compiles those modules with
mypyc into ``build/compiled/`` and records the sha256 of every source it compiled
(``manifest.json``). A package of them calls :func:`attach` from its
``__init__``: when the build is there and every one of its sources is the file it was
compiled from, the package's modules load from the build (the C extensions take the place
of the ``.py`` files, with the same names, classes and results); otherwise from the source.

``SMOFC_CORE`` chooses, for the whole process and the processes it starts:

- ``auto`` (or unset): compiled when the build is fresh, else interpreted. A build older
  than its source is never run: one line on stderr says which file changed, once (as for
  a build this process may not read: another user's);
- ``python``: interpreted, whatever is built;
- ``compiled``: compiled, or the interpreted core with :func:`problem` saying why not:
  ``smofc`` then refuses to start (one line, exit 2), a benchmark checks :func:`active`.

A value not among these runs the interpreted core too, and :func:`problem` names it.

The choice is all or nothing, made once per process: the compiled modules call each other
directly in C, so half a build must not run beside the other half's sources.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import sysconfig
from pathlib import Path

#: the tree's root (the directory holding the packages)
ROOT = Path(__file__).resolve().parents[1]
#: where scripts/build_core.py puts the extensions (their packages' layout under it)
BUILD_DIR = ROOT / "build" / "compiled"
#: the modules compiled, in the order mypyc is given them (one group, one shared library)
MODULES = (
    "smofc_common.units", "smofc_daemon.core.core", "smofc_daemon.core.observer", "smofc_daemon.core.fdi",
    "smofc_daemon.core.controllers", "smofc_daemon.core.reference", "smofc_daemon.core.rls",
    "smofc_daemon.core.thermal", "hw.noise", "hw.plant", "hw.sensors", "hw.faults", "hw.drive_io", "hw.sync_clock",
    "hw.drive", "hw.drive_shell", "smofc_common.frameio", "smofc_common.timing", "smofc_localbus.links",
    "smofc_daemon.daemon.supervision", "smofc_daemon.daemon.node", "smofc_daemon.daemon.axes",
    "smofc_protocol.layouts", "smofc.sim.steps", "smofc.sim.summary",
)
#: the shared library's name (mypyc's group): it sits in BUILD_DIR / "group"
GROUP = "smofc_compiled"
CHOICES = ("auto", "python", "compiled")

_decision: tuple[bool, str] | None = None


def source_of(module: str, root: Path = ROOT) -> Path:
    """The ``.py`` file of a dotted module name under ``root``."""
    return root.joinpath(*module.split(".")).with_suffix(".py")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check(build_dir: Path = BUILD_DIR, root: Path = ROOT) -> str:
    """Why the build in ``build_dir`` cannot run for the sources under ``root`` ('' if it can)."""
    manifest = build_dir / "manifest.json"
    try:
        if not manifest.is_file():
            return f"not built ({manifest} missing: scripts/build_core.py builds it)"
        m = json.loads(manifest.read_text())
        sources: dict[str, str] = m["sources"]
        suffix = m["ext_suffix"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        # OSError: another user's build this process may not read
        return f"unreadable ({manifest}: {e!r})"
    here = sysconfig.get_config_var("EXT_SUFFIX")
    if suffix != here:
        return f"built for another Python ({suffix}, this one loads {here})"
    if sorted(sources) != sorted(MODULES):
        return f"built from other modules ({', '.join(sorted(sources))})"
    for module in MODULES:
        src = source_of(module, root)
        if not src.is_file() or digest(src) != sources[module]:
            return f"older than its source ({src.relative_to(root)} changed since the build: scripts/build_core.py)"
    return ""


def choice() -> str:
    """SMOFC_CORE, or '' when it is none of :data:`CHOICES`."""
    c = os.environ.get("SMOFC_CORE", "auto") or "auto"
    return c if c in CHOICES else ""


def problem() -> str:
    """Why this process does not run what SMOFC_CORE asks for ('' when it does): a value
    not allowed, or ``compiled`` without a build that can run."""
    c = choice()
    if not c:
        return f"SMOFC_CORE: {os.environ.get('SMOFC_CORE')!r} is not allowed (allowed: {', '.join(CHOICES)})"
    why = decide()[1]
    return f"SMOFC_CORE=compiled: the compiled core is {why}" if c == "compiled" and why else ""


def decide() -> tuple[bool, str]:
    """(compiled?, why not) for this process, decided on the first call."""
    global _decision
    if _decision is None:
        c = choice()
        why = "SMOFC_CORE=python" if c == "python" else ("SMOFC_CORE not allowed" if not c else check())
        if why and c == "auto" and why.startswith(("older", "built", "unreadable")):
            print(f"smofc: the compiled core is {why}; running the interpreted one", file=sys.stderr)
        _decision = (not why, why)
    return _decision


def attach(package: str, path: list[str]) -> None:
    """Load ``package``'s compiled modules from the build when :func:`decide` says so:
    its directory in the build goes first on the package's ``__path__`` (an extension
    module there is found before the ``.py`` here), the group's library on ``sys.path``."""
    if not decide()[0]:
        return
    group = str(BUILD_DIR / "group")
    if group not in sys.path:
        sys.path.append(group)
    where = str(BUILD_DIR.joinpath(*package.split(".")))
    if where not in path:
        path.insert(0, where)


def active() -> str:
    """'compiled' or 'python': what this process runs (for benchmarks and reports)."""
    return "compiled" if decide()[0] else "python"
