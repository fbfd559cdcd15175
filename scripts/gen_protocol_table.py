"""Write the README's CAN protocol table from smofc_protocol/imdu.dbc and its fault table
from hw/faults.py FAULT_KINDS (each the single source of its facts).

Usage: python scripts/gen_protocol_table.py [--check]
With --check, exit 1 if README.md is not up to date (the test suite runs this).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this tree's DBC, whatever is installed

from hw.faults import FAULT_CODES, FAULT_KINDS  # noqa: E402
from smofc_protocol.protocol import load_dbc  # noqa: E402

BEGIN, END = "<!-- protocol-table:begin (generated from smofc_protocol/imdu.dbc) -->", "<!-- protocol-table:end -->"
F_BEGIN, F_END = "<!-- fault-table:begin (generated from hw/faults.py FAULT_KINDS) -->", "<!-- fault-table:end -->"


def fault_table() -> str:
    rows = ["| kind | code | parameters (units; sim default) | effect on `speed_meas` |", "|---|---|---|---|"]
    for name, k in FAULT_KINDS.items():
        ps = []
        for p in k.params:
            unit = f" {p.unit}" if p.unit else ""
            extra = [] if p.required else ["optional"]
            if p.default is not None:
                extra.append(f"sim {p.default:g}")
            ps.append(f"`--{p.name}`{unit}" + (f" ({', '.join(extra)})" if extra else ""))
        rows.append(f"| `{name}` | {FAULT_CODES[name]} | {', '.join(ps) or 'none'} | {k.doc} |")
    return "\n".join(rows)


def _splice(text: str, begin: str, end: str, body: str) -> str:
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + body + "\n" + text[b:]


def table() -> str:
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
            lead = f"| 0x{m.frame_id:03X} | {name} | {m.length} | {', '.join(m.senders)} | {period} " if first \
                else "| | | | | "
            rows.append(f"{lead}| `{s.name}`{mux} | {s.start}\\|{s.length} {kind} | {s.scale:g} | {rng} | {s.unit or ''} | {vals} |")
            first = False
    return "\n".join(rows)


def main() -> int:
    readme = ROOT / "README.md"
    text = readme.read_text()
    new = _splice(_splice(text, BEGIN, END, table()), F_BEGIN, F_END, fault_table())
    if "--check" in sys.argv:
        if new != text:
            print("README.md protocol or fault table is stale: run python scripts/gen_protocol_table.py", file=sys.stderr)
            return 1
        return 0
    readme.write_text(new)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
