"""Operator tools on the bus: ``smofc status``, ``smofc ref``, ``smofc clear``, ``smofc estop``."""

from __future__ import annotations

import json

import secrets
import sys
import time

from smofc_common.cli import add_can_overrides, can_kwargs, fail
from smofc_common.config import ConfigError, load_yaml
from smofc_protocol.addressing import add_node


def _bus(args):
    import can

    from smofc_common.config import DEFAULT_CAN, check_can_section

    section = dict(DEFAULT_CAN)
    if getattr(args, "config", None):
        data = load_yaml(args.config)
        section = data.get("can", section)
        if not isinstance(section, dict):
            raise ConfigError(f"{args.config}: can: {section!r} is not allowed (allowed: a mapping)")
        check_can_section(section)
    return can.Bus(**can_kwargs(section, args))


def _common(p) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML whose can: section names the bus (default: local bus 'imdu')")
    add_can_overrides(p)


def add_parser(sub) -> None:
    from smofc_daemon.core.reference import PROFILE_PARAMS

    p = sub.add_parser("status", help="show drive and controller state, read from the bus")
    p.add_argument("--watch", action="store_true", help="refresh twice a second until Ctrl-C")
    p.add_argument("--json", action="store_true", help="one JSON object with an entry per axis heard: node, state, "
                                                       "mode, reason, speeds, residual, and its frames by name")
    p.add_argument("--listen", type=float, default=0.4, metavar="S",
                   help="how long to listen per report (default 0.4 s)")
    _common(p)
    p.set_defaults(func=_status)

    p = sub.add_parser("ref", help="change the speed reference at run time (SPEED_REF)")
    units = {"speed_rpm": "rpm", "ramp_s": "s", "hold_s": "s", "accel_rpm_s": "rpm/s", "period_s": "s",
             "offset_rpm": "rpm", "steps": ""}
    prof = p.add_subparsers(dest="profile", metavar="PROFILE")
    prof.required = True
    for name, params in PROFILE_PARAMS.items():
        q = prof.add_parser(name, help=f"{name} profile")
        for par in params:
            q.add_argument(f"--{par.replace('_', '-')}", dest=par, type=float, metavar="VALUE",
                           help=f"{par} ({units[par]})" if units[par] else par)
        add_node(q)
        _common(q)
        q.set_defaults(func=_ref)

    for name, helptext in (("clear", "leave SAFE_STOP / clear a latched detection and a latched drive"),
                           ("estop", "emergency stop: every axis's controller to SAFE_STOP and drive to 0 V, latched")):
        q = sub.add_parser(name, help=helptext)
        q.add_argument("--target", choices=["all", "ctrl", "drive"], default="all")
        if name == "clear":
            add_node(q, None, "clear this node only")
        _common(q)
        q.set_defaults(func=_command, command=name)


def _command(args) -> int:
    from smofc_protocol.protocol import Codec

    from smofc_protocol.addressing import ALL_NODES

    codec = Codec()
    node = getattr(args, "node", None)  # an ESTOP goes to all: the machine stops as one
    bus = _bus(args)
    try:
        cmd = codec.choice_code("CTRL_COMMAND", "command", args.command.upper())
        tgt = codec.choice_code("CTRL_COMMAND", "target", args.target.upper())
        bus.send(codec.encode("CTRL_COMMAND", to=ALL_NODES if node is None else node, command=cmd, target=tgt))
        time.sleep(0.05)  # let every node's link take it before we leave the bus
    finally:
        bus.shutdown()
    print(f"sent {args.command} to {args.target}" + (f" of node {node}" if node is not None else " of every node"))
    return 0


def _ref(args) -> int:
    from smofc_protocol.protocol import Codec, multiframe
    from smofc_daemon.core.reference import PROFILE_PARAMS, reference_from_params

    names = PROFILE_PARAMS[args.profile]
    given = {n: getattr(args, n) for n in names if getattr(args, n) is not None}
    reference_from_params(args.profile, given, start_s=0.0)  # validates: ConfigError names the parameter
    # trailing parameters may be omitted; an inner gap would shift the order
    params = []
    for n in names:
        if n not in given:
            break
        params.append(given[n])
    if len(params) != len(given):
        fail(f"smofc ref {args.profile}", f"give the parameters in order: {', '.join(names)}")
    codec = Codec(node=args.node)
    frames = multiframe(codec, "SPEED_REF", secrets.randbelow(16),
                        {"profile": codec.choice_code("SPEED_REF", "profile", args.profile)}, params)
    bus = _bus(args)
    try:
        for f in frames:
            bus.send(f)
        time.sleep(0.05)
    finally:
        bus.shutdown()
    print(f"reference {args.profile} " + " ".join(f"{k}={v:g}" for k, v in zip(names, params)))
    return 0


def _collect(bus, codec, seconds: float) -> dict[int, dict]:
    """The last frame of each kind heard, by node (broadcast ones under every node heard)."""
    from smofc_protocol.protocol import node_frames_for

    by_node: dict[int, dict] = {}
    for name, node, v in node_frames_for(bus, codec, seconds):
        by_node.setdefault(node, {})[name] = v
    common = by_node.pop(0, {})
    return {n: {**common, **f} for n, f in sorted(by_node.items())} or ({1: common} if common else {})


def format_axes(axes: dict[int, dict], codec) -> str:
    """:func:`format_status` of each axis heard; a heading per axis when there are several."""
    if len(axes) == 1:
        return format_status(next(iter(axes.values())), codec)
    return "\n".join(f"axis {n}:\n" + "\n".join("  " + line for line in format_status(last, codec).splitlines())
                     for n, last in axes.items())


def format_status(last: dict, codec) -> str:
    ch = lambda msg, sig, v: codec.choices(msg, sig).get(int(v), str(v))  # noqa: E731
    lines = []
    hb = last.get("DRIVE_HEARTBEAT")
    lines.append(
        "drive:      "
        + (
            f"{ch('DRIVE_HEARTBEAT', 'state', hb['state'])}, fault "
            f"{ch('DRIVE_HEARTBEAT', 'fault_kind', hb['fault_kind'])}, "
            f"watchdog trips {hb['watchdog_trips']}, flags 0x{int(hb['error_flags']):03x}"
            if hb
            else "not heard"
        )
    )
    ch_hb = last.get("CTRL_HEARTBEAT")
    if ch_hb:
        reason = ch('CTRL_HEARTBEAT', 'reason', ch_hb['reason'])
        lines.append(f"controller: {ch('CTRL_HEARTBEAT', 'state', ch_hb['state'])}"
                     + (f" ({reason}{', latched: needs smofc clear' if ch_hb.get('latched') else ''})"
                        if reason != "none" else "")
                     + f", mode {ch('CTRL_HEARTBEAT', 'mode', ch_hb['mode'])}, overruns {ch_hb['overruns']}, missed "
                       f"samples {ch_hb['missed_samples']}")
    else:
        lines.append("controller: not heard")
    st, sg, enc = last.get("CTRL_STATUS"), last.get("CTRL_SIGNALS"), last.get("DRIVE_ENCODER")
    w_ref = f"{sg['w_ref']:.2f}" if sg else "-"
    w_meas = f"{enc['speed_meas']:.2f}" if enc else "-"
    if st:
        lines.append(f"speed:      w_ref {w_ref}  w_meas {w_meas}  w_hat {st['omega_hat']:.2f} rpm")
        lines.append(f"detection:  residual {st['residual']:.1f} rpm, threshold {st['threshold']:.1f} rpm")
    if sg:
        lines.append(f"command:    i_ref {sg['i_ref']:.3f} A, V {sg['voltage']:.3f} V" + (f", R_hat {sg['rls_r']:.3f} "
                                                                                          "ohm" if sg["rls_r"] else ""))
    tm = last.get("CTRL_TIMING")
    if tm:
        lines.append(f"timing:     wake p99 {tm['wake_p99']:.0f} us (max {tm['wake_max']:.0f}), exec p99 "
                     f"{tm['exec_p99']:.0f} us, missed cycles {tm['missed_cycles']}")
    cd, dd, d2 = last.get("CTRL_DIAG"), last.get("DRIVE_DIAG"), last.get("DRIVE_DIAG2")
    if cd:
        lines.append(f"ctrl rx:    bad length {cd['bad_length']}, bad value {cd['bad_value']}, stale "
                     f"{cd['stale_frames']}, "
                     f"refused {cd['refused']}")
    if dd or d2:
        parts = []
        if dd:
            parts.append(f"bad length {dd['bad_length']}, bad value {dd['bad_value']}, unknown kind "
                         f"{dd['unknown_kind']}, "
                         f"refused injections {dd['refused_inject']}")
        if d2:
            parts.append(f"stale commands {d2['stale_cmd']}, refused commands {d2['refused_ctrl']}, duplicate "
                         f"commands {d2['duplicate_cmd']}")
        lines.append("drive rx:   " + ", ".join(parts))
    return "\n".join(lines)


def status_json(last: dict, codec) -> dict:
    """The frames ``last`` holds, their signals decoded, a coded value as its DBC name."""
    out = {}
    for name, values in sorted(last.items()):
        msg = codec.message(name)
        coded = {sig.name for sig in msg.signals if sig.choices}
        out[name] = {k: (codec.choices(name, k).get(int(v), v) if k in coded else v) for k, v in values.items()}
    return out


def axes_json(axes: dict[int, dict], codec) -> dict:
    """One object: an entry per axis heard (node, state, mode, reason, latched, speeds in rpm,
    residual and threshold in rpm, the drive's state) and that axis's frames by name."""
    out = []
    for n, last in axes.items():
        fr = status_json(last, codec)
        hb, st, sg = fr.get("CTRL_HEARTBEAT", {}), fr.get("CTRL_STATUS", {}), fr.get("CTRL_SIGNALS", {})
        out.append({"node": n, "state": hb.get("state"), "mode": st.get("mode", hb.get("mode")),
                    "reason": hb.get("reason"), "latched": bool(hb.get("latched", 0)),
                    "w_ref_rpm": sg.get("w_ref"), "w_meas_rpm": fr.get("DRIVE_ENCODER", {}).get("speed_meas"),
                    "w_hat_rpm": st.get("omega_hat"), "residual_rpm": st.get("residual"),
                    "threshold_rpm": st.get("threshold"), "drive_state": fr.get("DRIVE_HEARTBEAT", {}).get("state"),
                    "frames": fr})
    return {"axes": out}


def _status(args) -> int:
    from smofc_protocol.protocol import Codec

    if not 0 < args.listen <= 60:
        from smofc_common.cli import fail

        fail("smofc status", f"--listen: {args.listen:g} is out of range (allowed: a number > 0 and <= 60 (s))")
    from smofc_protocol.protocol import EVERY_NODE

    codec = Codec(listen=EVERY_NODE)
    bus = _bus(args)
    try:
        while True:
            last = _collect(bus, codec, args.listen)
            text = json.dumps(axes_json(last, codec)) if args.json else format_axes(last, codec)
            if args.watch:
                sys.stdout.write("\x1b[2J\x1b[H" + text + "\n")
                sys.stdout.flush()
            else:
                print(text)
                return 0 if last else 1
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()
