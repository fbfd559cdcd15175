"""The configuration says each thing one way: one naming rule for units, one-line docs, and
an old key refused with one line naming its new name."""

from __future__ import annotations

import dataclasses
import typing

import pytest

from hw.config import DriveConfig
from smofc.sim.scenario import Scenario
from smofc_common.config import ConfigError, from_dict, renamed
from smofc_daemon.daemon.config import DaemonConfig

pytestmark = pytest.mark.quick

#: a key in one of these units ends in its suffix (time, rate, speed, current, voltage, share)
SUFFIX = {"s": "_s", "us": "_us", "ns": "_ns", "rpm": "_rpm", "A": "_a", "mA": "_ma", "V": "_v",
          "rpm/s": "_rpm_s", "rpm s": "_rpm_s", "rpm/A": "_rpm_per_a", "rpm/mA": "_rpm_per_ma", "1/s": "_per_s",
          "%": "_percent"}
#: the paper's and the model's own symbols keep their names: the SMC's boundary layer of the
#: current surface (A) and the observer's load-adaptation gain (1/s)
SYMBOLS = {"phi_i", "load_adaptation"}
ROOTS = (DaemonConfig, DriveConfig, Scenario)


def _leaves(cls: type, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            yield from _leaves(t, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", f


def _classes(cls: type, seen: set | None = None):
    seen = set() if seen is None else seen
    if cls in seen:
        return seen
    seen.add(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        args = typing.get_args(t) or (t,)
        for a in args:
            if dataclasses.is_dataclass(a):
                _classes(a, seen)
    return seen


@pytest.mark.parametrize("root", ROOTS, ids=lambda c: c.__name__)
def test_every_time_current_and_voltage_key_ends_in_its_unit(root):
    bad = [(k, f.metadata["unit"]) for k, f in _leaves(root)
           if f.metadata.get("unit") in SUFFIX and not f.name.endswith(SUFFIX[f.metadata["unit"]])
           and f.name not in SYMBOLS]
    assert not bad, bad


@pytest.mark.parametrize("root", ROOTS, ids=lambda c: c.__name__)
def test_every_key_s_doc_is_one_line(root):
    """What a key is, in one line (the reasons live in comments beside it): at most 100
    characters, one sentence."""
    bad = [(k, d) for k, f in _leaves(root) if (d := f.metadata.get("doc", "")) and (len(d) > 100 or ". " in d)]
    assert not bad, bad


@pytest.mark.parametrize("root", ROOTS, ids=lambda c: c.__name__)
def test_every_old_key_is_refused_naming_its_new_one(root):
    """Each RENAMED entry of each section: loading the old key fails with one line that names
    the new key; the new key exists."""
    leaves = {k for k, _ in _leaves(root)}
    paths = {cls: [] for cls in _classes(root)}

    def where(cls: type, prefix: str = "") -> None:
        paths[cls].append(prefix)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(hints[f.name]):
                where(hints[f.name], f"{prefix}{f.name}.")

    where(root)
    checked = 0
    for cls, prefixes in paths.items():
        for old, new in renamed(cls).items():
            for prefix in prefixes:
                # a dotted new name is in a sibling section (drive.realtime_priority -> realtime.priority)
                section = prefix.rstrip(".")
                base = section.rpartition(".")[0] if "." in new else section
                full_new = f"{base}.{new}" if base else new
                assert full_new in leaves, (cls.__name__, old, full_new)
                data: dict = {}
                node = data
                for part in prefix.rstrip(".").split(".") if prefix else []:
                    node = node.setdefault(part, {})
                node[old] = 1
                with pytest.raises(ConfigError) as exc:
                    from_dict(root, data)
                msg = str(exc.value)
                assert msg == f"{prefix}{old}: renamed (allowed: {full_new}, the same value)", msg
                checked += 1
    assert checked >= {"DaemonConfig": 8, "DriveConfig": 8, "Scenario": 2}[root.__name__], checked


def test_every_fault_parameter_in_a_unit_of_the_rule_ends_in_it_and_old_names_are_refused():
    """The fault table's parameters are keys too (``fault.<name>`` in the simulator,
    ``--<name>`` of ``smofc inject``): the paper's Sf and U keep their symbols."""
    from hw.faults import FAULT_KINDS, RENAMED_PARAMS, FaultError, make_fault

    bad = [(k, p.name, p.unit) for k, spec in FAULT_KINDS.items() for p in spec.params
           if p.unit in SUFFIX and not p.name.endswith(SUFFIX[p.unit]) and p.name not in ("slope", "u")]
    assert not bad, bad
    checked = 0
    for kind, spec in FAULT_KINDS.items():
        for old, new in RENAMED_PARAMS.items():
            if new in {p.name for p in spec.params}:
                with pytest.raises(FaultError, match=f"^{kind}.{old}: renamed \\(allowed: {new}, the same value\\)$"):
                    make_fault(kind, {old: 1.0})
                checked += 1
    assert checked == len(RENAMED_PARAMS) + 1, checked  # magnitude in abrupt and intermittent
