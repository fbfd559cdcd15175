"""The simulator guide's lockstep figures, re-run: write them, or check that the page still says them.

Usage: python scripts/sim_figures.py [--check] [--page FILE]

Runs every lockstep scenario docs/guide/simulator.md quotes (the closed-loop figures and
the controller comparison) and writes the two tables between their markers there. With
``--check``, writes nothing and exits 1 naming each figure whose value on the page
differs from the fresh one by more than the tolerance (the
test suite runs this): max(0.05 in the printed unit, 2 % of the value). The runs are
seeded and deterministic, so on one machine the figures repeat to the last digit; the
tolerance covers floating-point differences between numpy/BLAS builds and printed
rounding, and nothing a change of behaviour stays within.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smofc.sim.scenario import set_key  # noqa: E402
from smofc.sim.lockstep import simulate  # noqa: E402
from smofc.sim.scenario import load_scenario  # noqa: E402
#: the page the figures are quoted on
PAGE_NAME = "docs/guide/simulator.md"
MARKERS = {
    "closed-loop": ("<!-- sim-figures:begin (scripts/sim_figures.py) -->", "<!-- sim-figures:end -->"),
    "controllers": ("<!-- controller-table:begin (scripts/sim_figures.py) -->", "<!-- controller-table:end -->"),
}
#: (run, scenario, overrides, figures: (label, summary key, unit)), the command to repeat it
P = {"preset": "paper"}
REV = {"reference.profile": "reversal", "reference.speed_rpm": 500, "reference.accel_rpm_s": 1000,
       "reference.hold_s": 2, "duration_s": 30}
CLOSED_LOOP = [
    ("fault-free 100 rpm", "fault-free", {}, [("estimate RMS", "estimate_rms_rpm", "rpm"),
                                              ("tracking RMS", "tracking_rms_rpm", "rpm")]),
    ("abrupt disconnect at 10 s", "abrupt", {}, [("detection delay", "detection_delay_s", "s"),
                                                 ("true speed after it at least", "post_fault_min_true_over_ref", "%"),
                                                 ("RMS after detection", "tracking_rms_after_detection_rpm", "rpm")]),
    ("incipient (Sf 0.3, U 1 rpm/s), default", "incipient", {}, [("detection delay", "detection_delay_s", "s"),
                                                                 ("detections", "detections", "")]),
    ("same, paper preset (threshold 8 rpm; paper 4.2 s at its U)", "incipient", P,
     [("detection delay", "detection_delay_s", "s")]),
    ("paper preset, threshold 12 rpm (paper 5.6 s)", "incipient", {**P, "fdi.threshold_rpm": 12.0},
     [("detection delay", "detection_delay_s", "s")]),
    ("paper preset, 4 rpm", "incipient", {**P, "fdi.threshold_rpm": 4.0}, [("detections", "detections", "")]),
    ("same, robust policy", "incipient", {**P, "fdi.threshold_rpm": 4.0, "fdi.policy": "robust"},
     [("detections", "detections", "")]),
    ("reversals +-500 rpm, R +10 %, default", "fault-free", {**REV, "plant.r_scale": 1.1},
     [("false detections", "detections", ""), ("estimate RMS", "estimate_rms_rpm", "rpm")]),
    ("same, paper preset", "fault-free", {**P, **REV, "plant.r_scale": 1.1},
     [("false detections", "detections", ""), ("estimate RMS", "estimate_rms_rpm", "rpm")]),
    ("R +30 % over 60 s, default", "drift", {}, [("detections", "detections", "")]),
    ("same, paper preset (fixed model)", "drift", {**P, "rls.enabled": False}, [("detections", "detections", "")]),
]
CONTROLLER_KEYS = ("detection_delay_s", "recovery_time_s", "post_fault_peak_deviation_rpm",
                   "tracking_rms_after_detection_rpm", "tracking_rms_rpm")


def _run(scenario: str, overrides: dict) -> dict:
    sc = load_scenario(scenario, preset=overrides.get("preset"))
    for k, v in overrides.items():
        if k == "preset":
            continue
        sc = set_key(sc, k, str(v).lower() if isinstance(v, bool) else str(v))
    return simulate(sc).summary


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, int):
        return str(v)
    return f"{v:.2f}"


def _command(scenario: str, overrides: dict) -> str:
    sets = "".join(f" --preset {v}" if k == "preset" else f" --set {k}={str(v).lower() if isinstance(v, bool) else v}"
                   for k, v in overrides.items())
    return f"`smofc sim {scenario}{sets} --out DIR`"


def closed_loop_table() -> str:
    rows = ["| run | figures | command |", "|---|---|---|"]
    for label, scen, ov, figs in CLOSED_LOOP:
        s = _run(scen, ov)
        text = ", ".join(f"{name} {_fmt(s[key] * 100 if unit == '%' else s[key])}"
                         f"{' % of the reference' if unit == '%' else (' ' + unit) if unit else ''}"
                         for name, key, unit in figs)
        rows.append(f"| {label} | {text} | {_command(scen, ov)} |")
    return "\n".join(rows)


def controller_table() -> str:
    rows = ["| scenario | controller | detection delay (s) | recovery (s) | peak deviation (rpm) | "
            "RMS after detection (rpm) | RMS whole run (rpm) |", "|---|---|---|---|---|---|---|"]
    for scen in ("abrupt", "incipient"):
        for kind in ("itsm", "pi", "smc"):
            s = _run(scen, {"controller.kind": kind})
            rows.append(f"| {scen} | {kind} | " + " | ".join(_fmt(s.get(k)) for k in CONTROLLER_KEYS) + " |")
    return "\n".join(rows)


TABLES = {"closed-loop": closed_loop_table, "controllers": controller_table}
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?|—")


def _block(text: str, name: str) -> tuple[int, int]:
    begin, end = MARKERS[name]
    a, b = text.find(begin), text.find(end)
    if a < 0 or b < a:
        raise SystemExit(f"{PAGE_NAME}: markers of the {name} table not found ({begin} ... {end})")
    return a + len(begin), b


def _figures(table: str, name: str) -> list[tuple[str, list[str]]]:
    """(row, its figures) per data row: the numbers outside the label and command cells."""
    out = []
    n_label = 2 if name == "controllers" else 1
    for line in table.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        body = [c for c in cells[n_label:] if not c.startswith("`")]
        out.append((" / ".join(cells[:n_label]), NUMBER.findall(" ".join(body))))
    return out


def _close(a: str, b: str) -> bool:
    if a == "—" or b == "—":
        return a == b
    x, y = float(a), float(b)
    return abs(x - y) <= max(0.05, 0.02 * abs(y))


def main() -> int:
    args = sys.argv[1:]
    readme = Path(args[args.index("--page") + 1]) if "--page" in args else ROOT / PAGE_NAME
    text = readme.read_text()
    fresh = {name: fn() for name, fn in TABLES.items()}
    if "--check" in args:
        bad = []
        for name, table in fresh.items():
            a, b = _block(text, name)
            quoted, now = _figures(text[a:b], name), _figures(table, name)
            if [r for r, _ in quoted] != [r for r, _ in now]:
                bad.append(f"{name}: rows {[r for r, _ in quoted]} != {[r for r, _ in now]}")
                continue
            for (row, q), (_, n) in zip(quoted, now):
                if len(q) != len(n) or not all(_close(x, y) for x, y in zip(q, n)):
                    bad.append(f"{name} / {row}: the page says {q}, a run now gives {n}")
        if bad:
            print(f"{PAGE_NAME} lockstep figures drifted (python scripts/sim_figures.py rewrites them):\n  "
                  + "\n  ".join(bad), file=sys.stderr)
            return 1
        return 0
    for name, table in fresh.items():
        a, b = _block(text, name)
        text = text[:a] + "\n" + table + "\n" + text[b:]
    readme.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
