"""Node addressing: which node a frame is for or from, and the DBC for N nodes.

The layout is CANopen's: the function code in the high bits of the 11-bit ID, the node ID
in the low bits (CANopen: TPDO1 = 0x180 + node, heartbeat = 0x700 + node). Ours has more
message kinds than CANopen's 4-bit function code holds, so the node takes 5 bits and the
function 6: ``ID = base + node``, ``base`` a multiple of 0x20, nodes 1..31.

- Arbitration goes by function first, then by node: SYNC (0x080) beats an ESTOP (0x0A0),
  which beats every axis's VOLTAGE_CMD (0x100 + node), which beat every axis's samples; a
  heartbeat never delays a sample.
- Node 0 of a block is never a node: it is the broadcast ID of a message that may go to
  all (CTRL_COMMAND at 0x0A0: every node), and unused otherwise.
- Each message's addressing is the template's ``NodeAddressing`` attribute: 0 broadcast
  (SYNC), 1 per node (the default), 2 per node or to all at the base (CTRL_COMMAND).

``smofc_protocol/imdu_template.dbc`` is the one source; :func:`render_dbc` writes the DBC
of nodes 1..N from it, for cantools and bus analysers (message ``NAME_N<node>`` at
``base + node``). ``smofc_protocol/imdu.dbc`` is its output for nodes 1..8, kept in the
repository and checked against the template by the suite.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import cantools

TEMPLATE_PATH = Path(__file__).with_name("imdu_template.dbc")
#: the generated DBC kept in the repository (nodes 1..DEFAULT_NODES)
DBC_PATH = Path(__file__).with_name("imdu.dbc")
DEFAULT_NODES = 8

NODE_BITS = 5
NODE_MASK = (1 << NODE_BITS) - 1
#: node IDs are 1..MAX_NODE; 0 is the broadcast of a NODE_OR_ALL message
MAX_NODE = NODE_MASK
ALL_NODES = 0
BROADCAST, PER_NODE, NODE_OR_ALL = 0, 1, 2


def node_of(arbitration_id: int) -> int:
    """The node a per-node frame is for or from (0: a broadcast)."""
    return arbitration_id & NODE_MASK


def base_of(arbitration_id: int) -> int:
    """The function's base ID of a frame (its ID with the node bits cleared)."""
    return arbitration_id & ~NODE_MASK


def check_node(node: int) -> int:
    """``node`` if it is a node ID (1..MAX_NODE), else ValueError naming the range."""
    if isinstance(node, bool) or not isinstance(node, int) or not 1 <= node <= MAX_NODE:
        raise ValueError(f"node {node!r} is not a node ID (allowed: 1 .. {MAX_NODE})")
    return node


def add_node(p: argparse.ArgumentParser, default: int | None = 1, what: str = "the axis (its drive's node ID)"
             ) -> None:
    """``--node N`` on a CLI: a node ID 1..MAX_NODE, refused in one line otherwise."""

    def node(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = -1
        if not 1 <= n <= MAX_NODE:
            raise argparse.ArgumentTypeError(f"{text!r} is not a node ID (allowed: 1 .. {MAX_NODE})")
        return n

    p.add_argument("--node", type=node, default=default, metavar="N",
                   help=f"{what}, 1..{MAX_NODE} (default: {default if default is not None else 'all'})")


def addressing(message: cantools.database.can.Message) -> int:
    """BROADCAST, PER_NODE or NODE_OR_ALL, from the template's NodeAddressing attribute."""
    attr = message.dbc.attributes.get("NodeAddressing") if message.dbc else None
    return PER_NODE if attr is None else int(attr.value)


# the lines of a DBC that name a message by its ID (the template's forms)
_REFS = re.compile(r'^(BO_ |CM_ BO_ |CM_ SG_ |BA_ "\w+" BO_ |VAL_ |SIG_VALTYPE_ )(\d+)\b(.*)$')


def render_dbc(nodes: int = DEFAULT_NODES, template: str | Path = TEMPLATE_PATH) -> str:
    """The DBC of nodes 1..``nodes``: every per-node message once per node (``NAME_N<node>``
    at ``base + node``), broadcast ones as they are. A NODE_OR_ALL message keeps its base
    (to all) beside its per-node copies."""
    if not 1 <= nodes <= MAX_NODE:
        raise ValueError(f"nodes {nodes!r}: allowed 1 .. {MAX_NODE}")
    text = Path(template).read_text()
    db = cantools.database.load_string(text, database_format="dbc")
    if not isinstance(db, cantools.database.can.Database):
        raise TypeError(f"{template}: not a CAN database")
    kind = {m.frame_id: addressing(m) for m in db.messages}
    out: list[str] = []
    block: list[str] = []  # a BO_ line and its SG_ lines

    def flush() -> None:
        if not block:
            return
        m = _REFS.match(block[0])
        assert m is not None
        base = int(m.group(2))
        if kind[base] != PER_NODE:
            out.extend(block)
        for n in _copies(kind[base], nodes):
            name_rest = re.sub(r"^(\w+):", rf"\1_N{n}:", m.group(3).lstrip())
            out.append(f"BO_ {base + n} {name_rest}")
            out.extend(block[1:])
            out.append("")
        block.clear()

    for line in text.splitlines():
        if line.startswith("BO_ "):
            flush()
            block.append(line)
            continue
        if block:
            if line.startswith(" SG_"):
                block.append(line)
                continue
            flush()
        m = _REFS.match(line)
        if m is None or m.group(1) == "BO_ ":
            out.append(line)
            continue
        base = int(m.group(2))
        if kind[base] != PER_NODE:
            out.append(line)
        for n in _copies(kind[base], nodes):
            out.append(f"{m.group(1)}{base + n}{m.group(3)}")
    flush()
    return "\n".join(out).rstrip("\n") + "\n"


def _copies(kind: int, nodes: int) -> range:
    return range(1, nodes + 1) if kind != BROADCAST else range(0)


def main(argv: list[str] | None = None) -> int:
    """``python -m smofc_protocol.addressing [--nodes N] [-o FILE]``: write the DBC of N nodes."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m smofc_protocol.addressing", description=main.__doc__)
    ap.add_argument("--nodes", type=int, default=DEFAULT_NODES, help=f"nodes 1..N (at most {MAX_NODE})")
    ap.add_argument("-o", "--output", help="the file to write (default: standard output)")
    a = ap.parse_args(argv)
    try:
        text = render_dbc(a.nodes)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: {exc}\n")
    if a.output:
        Path(a.output).write_text(text)
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
