"""Write the documentation's generated parts from their one source each, or check them.

Usage: python scripts/gen_docs.py [--check]

- docs/reference/config.md: every key of the drive's and the daemon's YAML, from the
  config dataclasses' ``param`` metadata (default, unit, allowed values, doc);
- docs/reference/cli.md: every ``smofc`` command's ``--help``, from its argparse parser;
- docs/reference/protocol.md: the frame table, from smofc_protocol/imdu_template.dbc (and
  smofc_protocol/imdu.dbc, the DBC of nodes 1..8, rendered from it; smofc_protocol/layouts.py,
  every message's encode and decode, rendered from it to be compiled with the core);
- docs/guide/drive.md: the fault table, from hw/faults.py FAULT_KINDS.

Each goes between its markers in the page. With ``--check``, writes nothing and exits 1
naming each page that is stale (the test suite runs this).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import os
import sys
import typing
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this tree's sources, whatever is installed
DOCS = ROOT / "docs"
#: argparse wraps --help to the terminal's width: one width, whatever runs this
os.environ["COLUMNS"] = "100"

from hw.faults import FAULT_CODES, FAULT_KINDS  # noqa: E402
from smofc_protocol.addressing import BROADCAST, DBC_PATH, NODE_OR_ALL, addressing, render_dbc  # noqa: E402
from smofc_protocol.frame_layout import RENDERED, render_module  # noqa: E402
from smofc_protocol.protocol import load_dbc  # noqa: E402


def _markers(name: str, source: str) -> tuple[str, str]:
    return f"<!-- {name}:begin (generated from {source} by scripts/gen_docs.py) -->", f"<!-- {name}:end -->"


def fault_table() -> str:
    from smofc.tools.inject_cli import flag

    rows = ["| kind | code | `smofc inject` parameters (units; sim default, as `fault.<name>`) "
            "| effect on `speed_meas` |", "|---|---|---|---|"]
    for name, k in FAULT_KINDS.items():
        ps = []
        for p in k.params:
            unit = f" {p.unit}" if p.unit else ""
            extra = [] if p.required else ["optional"]
            if p.default is not None:
                extra.append(f"sim {p.default:g}")
            ps.append(f"`{flag(p.name)}`{unit}" + (f" ({', '.join(extra)})" if extra else ""))
        rows.append(f"| `{name}` | {FAULT_CODES[name]} | {', '.join(ps) or 'none'} | {k.doc} |")
    return "\n".join(rows)


def nominal_table() -> str:
    from smofc_common.nominal import NOMINAL

    rows = ["| symbol | value | unit | what it is |", "|---|---|---|---|"]
    rows += [f"| `{k}` | {v:g} | {u} | {_cell(d)} |" for k, (v, u, d) in NOMINAL.items()]
    return "\n".join(rows)


def cause_table() -> str:
    from smofc_daemon.daemon.supervision import CAUSES, REASONS
    rows = ["| cause | raised when | ends by itself with `loop.auto_recover: true` |", "|---|---|---|"]
    for r, c in CAUSES.items():
        if c.operator:
            ends = "never: `smofc clear`"
        else:
            ends = ("yes, unless it is the second stop within `loop.recover_holdoff_s` of an automatic recovery "
                    "(then it latches, said once in the log)" + (f", or {c.unless}" if c.unless else "")
                    + "; without `auto_recover`: `smofc clear`")
        rows.append(f"| `{REASONS[r]}` | {_cell(c.doc)} | {_cell(ends)} |")
    return "\n".join(rows)


def transition_table() -> str:
    from smofc_daemon.daemon.supervision import REASONS, RULES, STOP, WIRE_STATE, STATE_NAMES
    rows = ["| group | in | on | to | reason | when |", "|---|---|---|---|---|---|"]
    for r in RULES:
        to = "RECOVERING or LATCHED (the cause's table)" if r.target == STOP else r.target
        src = "any" if set(r.sources) == set(WIRE_STATE) else ", ".join(r.sources)
        rows.append(f"| {r.group} | {src} | `{r.on}` | {to} | {REASONS[r.reason] if r.reason else ''} | "
                    f"{_cell(r.doc)} |")
    rows += ["", "On the wire (CTRL_HEARTBEAT): " + ", ".join(
        f"{s} = {STATE_NAMES[w]}" for s, w in WIRE_STATE.items()) + "; LATCHED sets `latched`."]
    return "\n".join(rows)


def _id_cell(m) -> str:
    a = addressing(m)
    if a == BROADCAST:
        return f"0x{m.frame_id:03X}"
    return f"0x{m.frame_id:03X} + node" + (f" (0x{m.frame_id:03X}: all)" if a == NODE_OR_ALL else "")


def protocol_table() -> str:
    db = load_dbc()
    rows = ["| ID | message | DLC | sender | period | signal | bits | scale | range | unit | values |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        cyc = m.dbc.attributes.get("GenMsgCycleTime") if m.dbc else None
        period = f"{cyc.value} ms" if cyc and cyc.value else "on demand"
        sim = m.dbc.attributes.get("SimulationOnly") if m.dbc else None
        name = f"**{m.name}**" + (" (simulation only)" if sim and sim.value else "")
        first = True
        for s in m.signals:
            mux = ""
            if s.is_multiplexer:
                mux = " (mux)"
            elif s.multiplexer_ids:
                mux = f" [frame {','.join(map(str, s.multiplexer_ids))}]"
            kind = "float32" if s.is_float else ("signed" if s.is_signed else "unsigned")
            rng = f"{s.minimum:.10g} .. {s.maximum:.10g}" if s.minimum is not None else ""
            vals = ", ".join(f"{k}={v}" for k, v in s.choices.items()) if s.choices else ""
            lead = f"| {_id_cell(m)} | {name} | {m.length} | {', '.join(m.senders)} | {period} " if first \
                else "| | | | | "
            rows.append(f"{lead}| `{s.name}`{mux} | {s.start}\\|{s.length} {kind} | {s.scale:g} | {rng} | "
                        f"{s.unit or ''} | {vals} |")
            first = False
    return "\n".join(rows)


def _allowed(meta: dict) -> str:
    parts = []
    if "choices" in meta:
        parts.append("one of " + ", ".join(f"`{c}`" for c in meta["choices"]))
    for k, op in (("gt", ">"), ("min", ">="), ("lt", "<"), ("max", "<=")):
        if k in meta:
            parts.append(f"{op} {meta[k]:g}" if isinstance(meta[k], (int, float)) else f"{op} {meta[k]}")
    return ", ".join(parts)


def _value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if dataclasses.is_dataclass(v):
        return f"{type(v).__name__}(...)"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def config_rows(cls: type, prefix: str = "", defaults: Any = None) -> list[str]:
    """One table row per leaf key of ``cls``, nested sections recursed; the defaults are
    read from ``defaults`` (the built-in config: a section may default differently from its
    class, e.g. the drive's realtime.timer_slack_ns)."""
    rows = []
    hints = typing.get_type_hints(cls)
    obj = defaults if defaults is not None else cls()
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            rows += config_rows(t, key + ".", getattr(obj, f.name))
            continue
        meta = dict(f.metadata)
        rows.append(f"| `{key}` | `{_cell(_value(getattr(obj, f.name)))}` | {_cell(meta.get('unit', ''))} | "
                    f"{_cell(_allowed(meta))} | {_cell(meta.get('doc', ''))} |")
        elem = typing.get_args(t)[0] if typing.get_origin(t) is list else None
        if elem is not None and dataclasses.is_dataclass(elem):
            rows += config_rows(elem, key + "[i].")  # the keys of each entry, with their defaults
    return rows


def config_reference() -> str:
    from hw.config import DriveConfig
    from smofc_daemon.daemon.config import DaemonConfig

    out = []
    for title, cls, who in (("The daemon's configuration", DaemonConfig,
                             "`smofc run --config FILE` (and `smofc identify`, `smofc sim`'s `core.*`)"),
                            ("The drive's configuration", DriveConfig,
                             "`smofc drive --config FILE` (and `smofc sim`'s `drive.*`)")):
        out += [f"## {title}", "", f"Read by {who}.", "",
                "| key | default | unit | allowed | what it is |", "|---|---|---|---|---|"]
        out += config_rows(cls) + [""]
    return "\n".join(out).rstrip()


def cli_reference() -> str:
    from smofc.cli import SUBCOMMANDS, build_parser

    out = []
    top = build_parser([])
    out += ["## smofc", "", "```", top.format_help().rstrip(), "```", ""]
    for name in SUBCOMMANDS:
        p = build_parser([name])
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[name]
        buf = io.StringIO()
        with redirect_stdout(buf):
            parser.print_help()
        out += [f"## smofc {name}", "", "```", buf.getvalue().rstrip(), "```", ""]
    return "\n".join(out).rstrip()


#: page -> [(marker name, source named in the marker, generator)]
PARTS = {
    "reference/config.md": [("config-reference", "the config dataclasses", config_reference)],
    "reference/cli.md": [("cli-reference", "the argparse parsers", cli_reference)],
    "reference/protocol.md": [("protocol-table", "smofc_protocol/imdu_template.dbc", protocol_table)],
    "guide/drive.md": [("fault-table", "hw/faults.py FAULT_KINDS", fault_table),
                       ("nominal-table", "smofc_common/nominal.py NOMINAL", nominal_table)],
    "guide/daemon.md": [("cause-table", "smofc_daemon/daemon/supervision.py CAUSES", cause_table),
                        ("transition-table", "smofc_daemon/daemon/supervision.py RULES", transition_table)],
}


def _splice(text: str, begin: str, end: str, body: str, page: str) -> str:
    if begin not in text or end not in text:
        raise SystemExit(f"docs/{page}: markers not found ({begin} ... {end})")
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + body + "\n" + text[b:]


def main() -> int:
    check = "--check" in sys.argv
    stale = []
    for page, parts in PARTS.items():
        path = DOCS / page
        text = path.read_text()
        new = text
        for name, source, gen in parts:
            begin, end = _markers(name, source)
            new = _splice(new, begin, end, gen(), page)
        if new != text:
            stale.append(page)
            if not check:
                path.write_text(new)
    # the DBC of nodes 1..8 for cantools and bus analysers: rendered from the template
    dbc = render_dbc()
    if DBC_PATH.read_text() != dbc:
        stale.append("../" + str(DBC_PATH.relative_to(ROOT)))
        if not check:
            DBC_PATH.write_text(dbc)
    # the DBC's encode and decode as one module, compiled with the core
    mod, rendered = render_module(load_dbc()), ROOT / RENDERED
    if rendered.read_text() != mod:
        stale.append("../" + RENDERED)
        if not check:
            rendered.write_text(mod)
    if check and stale:
        print("generated documentation is stale (python scripts/gen_docs.py rewrites it): "
              + ", ".join(f"docs/{p}" for p in stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
