"""Operator tools on the bus: ``smofc status``, ``smofc ref``, ``smofc clear``, ``smofc estop``.

Shells over :mod:`smofc.client`: the client reads the bus and makes sense of it, these parse the
arguments and print.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from typing import Any

from smofc_common.cli import fail
from smofc_protocol.addressing import add_node

from smofc.tools.common import add_bus_options, client, exit_for

#: ``smofc status --watch`` refreshes this often, and forgets a frame this much older, s
WATCH_EVERY_S = 0.5
WATCH_FORGET_S = 1.0


def add_parser(sub) -> None:
    from smofc_daemon.core.reference import PROFILE_PARAMS

    p = sub.add_parser("status", help="show drive and controller state, read from the bus")
    p.add_argument("--watch", action="store_true", help="refresh twice a second until Ctrl-C")
    p.add_argument("--json", action="store_true", help="one JSON object with an entry per axis heard: node, state, "
                                                       "mode, reason, speeds, residual, and its frames by name")
    p.add_argument("--listen", type=float, default=0.4, metavar="S",
                   help="how long to listen before the first report (default 0.4 s)")
    add_bus_options(p)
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
        q.add_argument("--no-confirm", action="store_true", help="do not wait for the controller's CTRL_DIAG")
        add_node(q)
        add_bus_options(q)
        q.set_defaults(func=_ref)

    for name, helptext in (("clear", "leave SAFE_STOP / clear a latched detection and a latched drive"),
                           ("estop", "emergency stop: every axis's controller to SAFE_STOP and drive to 0 V, latched")):
        q = sub.add_parser(name, help=helptext)
        q.add_argument("--target", choices=["all", "ctrl", "drive"], default="all")
        if name == "clear":
            add_node(q, None, "clear this node only")
        add_bus_options(q)
        q.set_defaults(func=_command, command=name)


def _command(args) -> int:
    from smofc.client import ClientError

    node = getattr(args, "node", None)  # an ESTOP goes to all: the machine stops as one
    try:
        with client(args) as c:
            if args.command == "clear":
                c.clear(args.target, node=node)
            else:
                c.estop(args.target)
    except ClientError as exc:
        exit_for(f"smofc {args.command}", exc)
    print(f"sent {args.command} to {args.target}" + (f" of node {node}" if node is not None else " of every node"))
    return 0


def _ref(args) -> int:
    from smofc.client import ClientError
    from smofc_daemon.core.reference import PROFILE_PARAMS

    names = PROFILE_PARAMS[args.profile]
    given = {n: getattr(args, n) for n in names if getattr(args, n) is not None}
    rpm = given.pop("speed_rpm", 0.0)
    try:
        with client(args) as c:
            c.set_speed(rpm, profile=args.profile, node=args.node, confirm=not args.no_confirm, **given)
    except ClientError as exc:
        exit_for(f"smofc ref {args.profile}", exc)
    shown = {n: getattr(args, n) for n in names if getattr(args, n) is not None}
    print(f"reference {args.profile} " + " ".join(f"{k}={v:g}" for k, v in shown.items()))
    return 0


def format_axes(axes: dict[int, Any]) -> str:
    """:func:`format_status` of each axis (an AxisStatus); a heading per axis when there are several."""
    if len(axes) == 1:
        return format_status(next(iter(axes.values())).frames)
    return "\n".join(f"axis {n}:\n" + "\n".join("  " + line for line in format_status(st.frames).splitlines())
                     for n, st in axes.items())


@functools.lru_cache(maxsize=1)
def _codec():
    """The DBC's value tables, for the names of coded values (one Codec for every report)."""
    from smofc_protocol.protocol import Codec

    return Codec()


def _choices():
    codec = _codec()
    return lambda msg, sig, v: codec.choices(msg, sig).get(int(v), str(v))


def format_status(last: dict) -> str:
    """One axis's frames (AxisStatus.frames) as the lines ``smofc status`` prints."""
    ch = _choices()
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


def frames_json(last: dict) -> dict:
    """One axis's frames with each coded value as its DBC name."""
    codec = _codec()
    out = {}
    for name, values in sorted(last.items()):
        msg = codec.message(name)
        coded = {sig.name for sig in msg.signals if sig.choices}
        out[name] = {k: (codec.choices(name, k).get(int(v), v) if k in coded else v) for k, v in values.items()}
    return out


def axes_json(axes: dict[int, Any]) -> dict:
    """One object: an entry per axis (an AxisStatus) with node, state, mode, reason, latched,
    speeds in rpm, residual and threshold in rpm, the drive's state, and its frames by name."""
    return {"axes": [{"node": n, "state": st.state, "mode": st.mode, "reason": st.reason, "latched": st.latched,
                      "w_ref_rpm": st.w_ref_rpm, "w_meas_rpm": st.w_meas_rpm, "w_hat_rpm": st.w_hat_rpm,
                      "residual_rpm": st.residual_rpm, "threshold_rpm": st.threshold_rpm,
                      "drive_state": st.drive_state, "frames": frames_json(dict(st.frames))}
                     for n, st in axes.items()]}


def _status(args) -> int:
    from smofc.client import ClientError, NoAnswer

    if not 0 < args.listen <= 60:
        fail("smofc status", f"--listen: {args.listen:g} is out of range (allowed: a number > 0 and <= 60 (s))")
    try:
        with client(args) as c:
            while True:
                try:
                    axes = c.status(listen=args.listen, max_age=WATCH_FORGET_S if args.watch else None)
                except NoAnswer as exc:
                    if not args.watch:
                        raise
                    axes, text = {}, str(exc)
                if axes:
                    text = json.dumps(axes_json(axes)) if args.json else format_axes(axes)
                if not args.watch:
                    print(text)
                    return 0
                sys.stdout.write("\x1b[2J\x1b[H" + text + "\n")
                sys.stdout.flush()
                time.sleep(WATCH_EVERY_S)
    except KeyboardInterrupt:
        return 0
    except ClientError as exc:
        exit_for("smofc status", exc)
