"""``smofc inject KIND``: a sensor fault into the drive, over :mod:`smofc.client` (which
checks it against the fault table, sends the FAULT_INJECT frames and reads the drive's
DRIVE_DIAG to confirm)."""

from __future__ import annotations

import argparse
import math

from hw.faults import FAULT_KINDS, RENAMED_PARAMS, make_fault
from smofc_common.cli import OneLineParser, renamed
from smofc_protocol.addressing import add_node

from smofc.tools.common import add_bus_options, client, exit_for


def add_parser(sub) -> None:
    p = sub.add_parser(
        "inject",
        help="inject a speed-sensor fault into the drive",
        description="Inject a speed-sensor fault into the running drive (FAULT_INJECT frames, see "
                    "smofc_protocol/imdu_template.dbc). "
        "The fault acts on speed_meas only.",
    )
    kinds = p.add_subparsers(dest="kind", metavar="KIND", parser_class=OneLineParser)
    kinds.required = True
    for name, spec in FAULT_KINDS.items():
        k = kinds.add_parser(name, help=spec.doc, description=f"{name}: {spec.doc}")
        for ps in spec.params:
            rng = ps.allowed()
            req = "" if ps.required else " (optional)"
            k.add_argument(flag(ps.name), dest=ps.name, type=_number, required=ps.required, metavar="VALUE",
                           help=f"{ps.doc}: {rng}{req}")
            old = next((o for o, n in RENAMED_PARAMS.items() if n == ps.name), None)
            if old is not None:
                renamed(k, flag(old), flag(ps.name))
        k.add_argument("--at", type=_number, default=0.0, metavar="SECONDS",
                       help="start this many seconds after the drive receives it (default 0: at once)")
        k.add_argument("--no-confirm", action="store_true", help="do not wait for the drive's DRIVE_DIAG")
        add_node(k, 1, "the drive to inject into (its node ID)")
        add_bus_options(k)
        k.set_defaults(func=_run)


def flag(name: str) -> str:
    """A fault parameter's option: ``magnitude_rpm`` -> ``--magnitude-rpm`` (the CLIs' dashes)."""
    return "--" + name.replace("_", "-")


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _run(args) -> int:
    from smofc.client import ClientError

    prog = f"smofc inject {args.kind}"
    spec = FAULT_KINDS[args.kind]
    params = {ps.name: getattr(args, ps.name) for ps in spec.params if getattr(args, ps.name) is not None}
    try:
        with client(args) as c:
            c.inject(args.kind, node=args.node, at=args.at, confirm=not args.no_confirm, **params)
    except ClientError as exc:
        exit_for(prog, exc)
    fault = make_fault(args.kind, params, start=args.at)  # what the client checked and sent, for the line below
    desc = " ".join(f"{k}={v:g}" for k, v in fault.params.items())
    when = f" in {fault.start:g} s" if fault.start else ""
    print(f"{'sent' if args.no_confirm else 'injected'} {args.kind} {desc}{when}".rstrip())
    return 0
