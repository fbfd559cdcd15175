"""The compiled core (scripts/build_core.py, smofc_common/compiled.py) is the same core.

Both paths run here, each in a process of its own (SMOFC_CORE=compiled, SMOFC_CORE=python),
and must agree bit for bit: lockstep arithmetic is deterministic, and the compiled modules
are the same source doing the same IEEE 754 double operations in the same order, so no
tolerance is allowed. scripts/test.sh builds the core before the suite; a missing or stale
build fails here rather than letting the suite pass on the interpreted path alone.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig

import pytest

from smofc_common import compiled
from tests.support.common import ROOT, SMOFC

pytestmark = pytest.mark.lockstep

#: every built-in scenario in full, under the default and the paper's settings: each run's
#: summary (without its wall-time keys) and the sha256 of all its signals
RUNS = """
import hashlib, json, sys
from array import array
from smofc_common import compiled
from smofc.sim.lockstep import TIMING_KEYS, simulate
from smofc.sim.scenario import BUILTIN, load_scenario
out = {"active": compiled.active()}
for name in BUILTIN:
    for preset in (None, "paper"):
        res = simulate(load_scenario(name, preset=preset))
        h = hashlib.sha256()
        for key in sorted(res.signals):
            h.update(key.encode() + array("d", res.signals[key]).tobytes())
        summary = {k: v for k, v in res.summary.items() if k not in TIMING_KEYS}
        # a study's run (its signals not kept): the same summary, events and the columns it keeps
        lean = simulate(load_scenario(name, preset=preset), signals=False)
        same = ({k: v for k, v in lean.summary.items() if k not in TIMING_KEYS} == summary
                and lean.events == res.events and lean.signals == {k: res.signals[k] for k in lean.signals}
                and sorted(lean.signals) == ["t", "w_hat", "w_ref", "w_true"])
        out[f"{name}/{preset or 'default'}"] = {"summary": summary, "signals": h.hexdigest(),
                                                "events": [e.kind for e in res.events], "lean_same": same}
json.dump(out, sys.stdout)
"""

#: where each module compiled comes from in a process of the given choice
ORIGINS = """
import importlib, json, sys
from smofc_common import compiled
print(json.dumps({"active": compiled.active(),
                  **{m: importlib.import_module(m).__file__ for m in compiled.MODULES}}))
"""


def run_as(choice: str, code: str, timeout: float = 240.0) -> dict:
    env = dict(os.environ, SMOFC_CORE=choice)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_build_is_fresh_and_each_choice_loads_what_it_says():
    """scripts/test.sh built the core from this tree: every compiled module loads from the
    build under SMOFC_CORE=compiled (and by default), and from its .py under python."""
    assert compiled.check() == "", compiled.check()
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    for choice in ("compiled", "auto"):
        got = run_as(choice, ORIGINS)
        assert got.pop("active") == "compiled"
        for module, path in got.items():
            assert path.startswith(str(compiled.BUILD_DIR)) and path.endswith(suffix), (choice, module, path)
    got = run_as("python", ORIGINS)
    assert got.pop("active") == "python"
    for module, path in got.items():
        assert path == str(compiled.source_of(module)), (module, path)


def test_every_scenario_runs_bit_for_bit_the_same_compiled_and_interpreted():
    """Each built-in scenario in full, default and paper settings: the same summary, the
    same events, the same signals to the last bit (their sha256). And on either path a run
    that keeps only its summary's columns (a study's) has the same summary and events."""
    c, p = run_as("compiled", RUNS), run_as("python", RUNS)
    assert (c.pop("active"), p.pop("active")) == ("compiled", "python")
    assert list(c) == list(p) and len(c) == 12
    for key in c:
        assert c[key] == p[key], key
        assert c[key]["lean_same"] is True, key


def test_the_behaviour_digests_are_the_same_compiled_and_interpreted():
    """scripts/behaviour_digest.py: the controller node in exact time (every supervision
    cause, CLEARs, ESTOPs) and eight `smofc sim` runs of other detector, threshold and
    policy parts. The core the daemon runs is the compiled one by default."""
    digests = {}
    for choice in ("compiled", "python"):
        r = subprocess.run([sys.executable, "scripts/behaviour_digest.py"], cwd=ROOT, capture_output=True, text=True,
                           env=dict(os.environ, SMOFC_CORE=choice), timeout=300)
        assert r.returncode == 0, r.stderr
        digests[choice] = json.loads(r.stdout.strip().splitlines()[-1])
    assert digests["compiled"] == digests["python"]


def test_a_build_older_than_its_source_is_never_run(tmp_path):
    """A source edited after the build: check() names it; a missing manifest says not
    built; a bad SMOFC_CORE is refused in one line (exit 2 from the CLI, naming the
    variable, its value and what is allowed)."""
    root = tmp_path / "tree"
    for module in compiled.MODULES:
        dst = compiled.source_of(module, root)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(compiled.source_of(module), dst)
    shutil.copy(compiled.BUILD_DIR / "manifest.json", tmp_path / "manifest.json")
    assert compiled.check(tmp_path, root) == ""
    edited = compiled.source_of("hw.plant", root)
    edited.write_text(edited.read_text() + "\n# edited\n")
    why = compiled.check(tmp_path, root)
    assert why.startswith("older than its source") and "hw/plant.py" in why, why
    (tmp_path / "manifest.json").unlink()
    assert compiled.check(tmp_path, root).startswith("not built")

    r = subprocess.run([*SMOFC, "sim", "--help"], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, SMOFC_CORE="fast"), timeout=60)
    assert r.returncode == 2, r
    assert r.stderr.strip().splitlines() == ["smofc: SMOFC_CORE: 'fast' is not allowed (allowed: auto, python, "
                                             "compiled)"], r.stderr


def test_compiled_asked_for_and_not_runnable_is_refused_and_auto_says_why(monkeypatch, capsys):
    """With a build that cannot run (here: check() says a source changed), SMOFC_CORE=compiled
    is a problem the CLI refuses to start on; auto runs the interpreted core and says why
    in one line on stderr; python says nothing."""
    stale = "older than its source (hw/plant.py changed since the build: scripts/build_core.py)"
    monkeypatch.setattr(compiled, "check", lambda *a: stale)
    for choice, active, problem, said in (
            ("compiled", "python", f"SMOFC_CORE=compiled: the compiled core is {stale}", ""),
            ("auto", "python", "", f"smofc: the compiled core is {stale}; running the interpreted one\n"),
            ("python", "python", "", "")):
        monkeypatch.setenv("SMOFC_CORE", choice)
        monkeypatch.setattr(compiled, "_decision", None)
        assert (compiled.active(), compiled.problem()) == (active, problem), choice
        assert capsys.readouterr().err == said, choice


@pytest.mark.parametrize("where", ["smofc_daemon.core.core:CoreOutput", "hw.drive_io:Sample"])
def test_the_written_out_constructors_take_every_field_in_order(where):
    """CoreOutput and Sample write their __init__ out (the one @dataclass generates is
    Python, called every tick): it takes every field, in the fields' order, and sets it."""
    import dataclasses
    import importlib

    module, name = where.split(":")
    cls = getattr(importlib.import_module(module), name)
    fields = dataclasses.fields(cls)
    # a value unlike the field's default for each (the compiled dataclass's field types
    # are classes, the interpreted one's strings)
    kinds = {"float": lambda k: k + 0.5, "int": lambda k: k, "bool": lambda k: k % 2 == 1}
    type_names = [f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type)) for f in fields]
    values = [kinds.get(t, lambda k: None)(k) for k, t in enumerate(type_names)]
    assert sum(v is None for v in values) <= 1, type_names  # CoreOutput.event (an object) alone
    obj = cls(*values)
    assert [getattr(obj, f.name) for f in fields] == values
    if name == "CoreOutput":
        # the record, written out too: every record field, in RECORD's order, of its own type
        from smofc_daemon.core.core import RECORD, record

        got = record(obj)
        want = tuple(getattr(obj, n) for n in RECORD)
        assert got == want and [type(x) for x in got] == [type(x) for x in want]
