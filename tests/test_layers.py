"""The package layout is the architecture: who may import whom.

    smofc            dispatcher, lockstep simulator, experiments (composes both sides)
      hw             the drive side: plant, sensors, faults, drive emulator
      smofc_daemon   the controller side: control core, real-time daemon, telemetry
        smofc_protocol   the contract between them (imdu.dbc and its codecs)
        smofc_common     config, clocks, process and frame helpers
        smofc_localbus   the host-local CAN transport (a python-can interface)

A package may import those below it, never the one beside it or above it: the controller
runs against a real drive with no simulator installed, and the drive emulator stands in
for any controller."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.common import ROOT

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

OURS = {"smofc", "hw", "smofc_daemon", "smofc_protocol", "smofc_common", "smofc_localbus"}
ALLOWED = {
    "smofc": OURS,
    "hw": {"hw", "smofc_protocol", "smofc_common", "smofc_localbus"},
    "smofc_daemon": {"smofc_daemon", "smofc_protocol", "smofc_common", "smofc_localbus"},
    "smofc_protocol": {"smofc_protocol", "smofc_common"},
    "smofc_common": {"smofc_common"},
    "smofc_localbus": {"smofc_localbus", "smofc_common"},
}


def imports_of(package: str) -> dict[str, set[str]]:
    """Top-level packages of ours each module of ``package`` imports (anywhere in it)."""
    out = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        out[str(path.relative_to(ROOT))] = names & OURS
    return out


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_package_imports_only_the_layers_below_it(package):
    found = imports_of(package)
    assert found, f"{package}: no modules found"
    bad = {mod: sorted(names - ALLOWED[package]) for mod, names in found.items() if names - ALLOWED[package]}
    assert not bad, bad


def test_the_rule_is_checked_on_real_imports():
    """The checker itself: it sees the imports a module has (a test that could not fail
    would pass on an empty tree)."""
    assert "smofc_protocol" in imports_of("smofc_daemon")["smofc_daemon/daemon/node.py"]
    assert "hw" in imports_of("smofc")["smofc/sim/lockstep.py"]


def _test_imports(path: Path) -> set[str]:
    """The modules under tests/ that ``path`` imports."""
    mods = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("tests"):
            mods.add(node.module)
        elif isinstance(node, ast.Import):
            mods |= {a.name for a in node.names if a.name.startswith("tests")}
    return mods


def test_tests_take_their_helpers_from_tests_support_only():
    """No test module imports another test module or conftest.py (pytest's, not ours to
    import): what several use is in tests/support/; scripts that model the suite's setups
    (the guest's timing, the identified motors) import it from there too."""
    bad = {}
    for path in sorted((ROOT / "tests").glob("test_*.py")) + sorted((ROOT / "scripts").rglob("*.py")):
        wrong = {m for m in _test_imports(path) if not m.startswith("tests.support")}
        if wrong:
            bad[str(path.relative_to(ROOT))] = sorted(wrong)
    assert not bad, bad
    # and the check sees such an import
    probe = ROOT / "tests" / "test_layers.py"
    assert "tests.support.common" in _test_imports(probe)


@pytest.mark.quick
def test_the_tree_passes_its_lint():
    """ruff with pyproject.toml's [tool.ruff]: pyflakes, pycodestyle, bugbear, lines within
    120; a line too long (given on stdin) fails it."""
    def run(*args: str, input: str | None = None) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "ruff", "check", "-q", "--no-cache", *args], input=input,
                              capture_output=True, text=True, cwd=ROOT)

    r = run(".")
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("--stdin-filename", "smofc_common/x.py", "-", input="X = '" + "x" * 130 + "'\n")
    assert r.returncode == 1 and "E501" in r.stdout, r.stdout + r.stderr


def test_the_core_the_protocol_and_the_common_layer_type_check_strictly(tmp_path):
    """mypy with pyproject.toml's [tool.mypy] (strict on smofc_daemon/core, smofc_protocol,
    smofc_common, the client and the documentation's examples that use it); the same
    configuration refuses an unannotated function, and a script that takes a field the
    client may leave None for a number."""
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"), *args],
                              capture_output=True, text=True, cwd=ROOT)

    r = run()
    assert r.returncode == 0, r.stdout + r.stderr
    bad = tmp_path / "untyped.py"
    bad.write_text("def f(x):\n    return x\n")
    r = run(str(bad))
    assert r.returncode == 1 and "no-untyped-def" in r.stdout, r.stdout + r.stderr
    user = tmp_path / "user.py"
    user.write_text("from smofc.client import Client\n\n\ndef f(c: Client) -> float:\n"
                    "    return c.status(1).w_hat_rpm + 1.0\n")
    r = run(str(user))
    assert r.returncode == 1 and "Unsupported operand types" in r.stdout, r.stdout + r.stderr


def test_the_tools_decode_nothing_themselves():
    """One decoding path: `smofc status`, `ref`, `clear`, `estop` and `inject` are shells
    over smofc.client; none of them opens a bus, reads a frame or decodes one."""
    for path in sorted((ROOT / "smofc/tools").glob("*.py")):
        text = path.read_text()
        for needle in ("can.Bus(", ".recv(", "decode", "frames_for", "FrameIO"):
            assert needle not in text, f"{path.relative_to(ROOT)}: {needle}"
    assert "smofc.client" in (ROOT / "smofc/tools/common.py").read_text()
