"""``smofc inject KIND``: send a sensor fault to the drive as FAULT_INJECT frames."""

from __future__ import annotations

import argparse
import math
import secrets
import sys

from hw.faults import FAULT_KINDS, RENAMED_PARAMS, FaultError, make_fault
from smofc_common.cli import OneLineParser, add_can_overrides, can_kwargs, fail, renamed
from smofc_common.config import ConfigError, load_yaml
from smofc_protocol.addressing import add_node

# The drive reports refusals in DRIVE_DIAG at 10 Hz. Each wait for one is 10 periods: a
# new node joins the drive's sends at its next maintain(), and a drive or a tool on a
# loaded host may be late by more than a period (with 2.5 periods, CI saw "no drive
# answered" from a running drive). Without a drive the tool says so after 2 s.
_CONFIRM_S = 1.0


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
        k.add_argument("--config", metavar="FILE", help="YAML whose can: section names the bus (default: local bus "
                                                        "'imdu')")
        k.add_argument("--no-confirm", action="store_true", help="do not wait for the drive's DRIVE_DIAG")
        add_node(k, 1, "the drive to inject into (its node ID)")
        add_can_overrides(k)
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


def _can_section(path: str | None) -> dict:
    from smofc_common.config import DEFAULT_CAN, check_can_section

    if path is None:
        return dict(DEFAULT_CAN)
    data = load_yaml(path)
    can = data.get("can", DEFAULT_CAN)
    if not isinstance(can, dict):
        raise ConfigError(f"{path}: can: {can!r} is not allowed (allowed: a mapping of can.Bus keyword arguments)")
    check_can_section(can)
    return dict(can)


def _run(args) -> int:
    import can

    from smofc_protocol.protocol import Codec, multiframe

    prog = f"smofc inject {args.kind}"
    spec = FAULT_KINDS[args.kind]
    values = [getattr(args, ps.name) for ps in spec.params]
    try:
        fault = make_fault(
            args.kind, {ps.name: v for ps, v in zip(spec.params, values) if v is not None}, start=args.at
        )
    except FaultError as exc:
        fail(prog, str(exc))
    params = [fault.params[ps.name] for ps in spec.params if ps.name in fault.params]
    codec = Codec(accept={"DRIVE_DIAG"}, node=args.node)
    frames = multiframe(
        codec, "FAULT_INJECT", secrets.randbelow(16), {"kind": fault.code, "delay": fault.start}, params
    )

    bus = can.Bus(**can_kwargs(_can_section(args.config), args))
    try:
        before = None if args.no_confirm else _next_diag(bus, codec, _CONFIRM_S)
        for f in frames:
            bus.send(f)
        after = None
        if not args.no_confirm:
            # The first DIAG after sending may have left the drive before our frames
            # arrived; the second one was certainly made after them.
            first = _next_diag(bus, codec, _CONFIRM_S)
            after = _next_diag(bus, codec, _CONFIRM_S) if first is not None else None
    finally:
        bus.shutdown()
    desc = " ".join(f"{k}={v:g}" for k, v in fault.params.items())
    when = f" in {fault.start:g} s" if fault.start else ""
    if args.no_confirm:
        print(f"sent {args.kind} {desc}{when}".rstrip())
        return 0
    if before is not None and after is not None and after["refused_inject"] != before["refused_inject"]:
        fail(prog, "refused by the drive (allow_fault_injection is false in its config)", code=1)
    if after is None:
        sys.stderr.write(f"{prog}: warning: sent, but no drive answered on the bus to confirm\n")
        return 0
    print(f"injected {args.kind} {desc}{when}".rstrip())
    return 0


def _next_diag(bus, codec, timeout: float) -> dict | None:
    from smofc_protocol.protocol import frames_for

    return next((v for name, v in frames_for(bus, codec, timeout) if name == "DRIVE_DIAG"), None)
