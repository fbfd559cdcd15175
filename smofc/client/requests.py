"""The frames of each request, checked before anything is sent. Pure: values in, frames out.

The checks are the receivers' own: a speed profile is validated as the controller's
config validates it (``smofc_daemon/core/reference.py``), a fault as the drive's table
does (``hw/faults.py``). A refusal is a :class:`BadParameter` naming the call.
"""

from __future__ import annotations

import secrets
from typing import Any

import can

from hw.faults import FAULT_KINDS, FaultError, FaultSpec, make_fault
from smofc_common.config import ConfigError
from smofc_daemon.core.reference import PROFILE_PARAMS, reference_from_params
from smofc_protocol.addressing import ALL_NODES, check_node
from smofc_protocol.protocol import Codec, multiframe

from smofc.client.errors import BadParameter

TARGETS = ("all", "ctrl", "drive")


def call(name: str, *args: Any, **kw: Any) -> str:
    """How a request is named in its errors: ``inject('abrupt', node=2)``."""
    parts = [repr(a) for a in args] + [f"{k}={v!r}" for k, v in kw.items() if v is not None]
    return f"{name}({', '.join(parts)})"


def node_arg(what: str, node: int | None) -> int | None:
    if node is None:
        return None
    try:
        return check_node(int(node))
    except (ValueError, TypeError) as exc:
        raise BadParameter(f"{what}: {exc}") from None


def _to(frames: list[can.Message], codec: Codec, message: str, node: int) -> list[can.Message]:
    for f in frames:
        f.arbitration_id = codec.frame_id(message, node)
    return frames


def speed_frames(codec: Codec, what: str, node: int, rpm: float, profile: str,
                 params: dict[str, float]) -> list[can.Message]:
    """SPEED_REF frames of ``profile`` with ``speed_rpm = rpm`` and ``params`` (the
    profile's other parameters, by name), to ``node``'s controller."""
    if profile not in PROFILE_PARAMS:
        raise BadParameter(f"{what}: profile: {profile!r} is not allowed (allowed: {', '.join(PROFILE_PARAMS)})")
    names = PROFILE_PARAMS[profile]
    given = dict(params)
    if "speed_rpm" in names:
        given["speed_rpm"] = rpm
    elif rpm:
        raise BadParameter(f"{what}: profile {profile!r} takes no speed (give 0)")
    try:
        reference_from_params(profile, given, start_s=0.0)
    except ConfigError as exc:
        raise BadParameter(f"{what}: {exc}") from None
    # trailing parameters may be left out (the profile's defaults); an inner gap would shift the order
    values = []
    for n in names:
        if n not in given:
            break
        values.append(float(given[n]))
    if len(values) != len(given):
        raise BadParameter(f"{what}: give the parameters in order: {', '.join(names)}")
    frames = multiframe(codec, "SPEED_REF", secrets.randbelow(16),
                        {"profile": codec.choice_code("SPEED_REF", "profile", profile)}, values)
    return _to(frames, codec, "SPEED_REF", node)


def inject_frames(codec: Codec, what: str, node: int, kind: str, at: float,
                  params: dict[str, float]) -> tuple[list[can.Message], FaultSpec]:
    """FAULT_INJECT frames of fault ``kind`` starting ``at`` s after the drive receives them."""
    try:
        fault = make_fault(kind, params, start=at)
    except FaultError as exc:
        raise BadParameter(f"{what}: {exc}") from None
    values = [fault.params[ps.name] for ps in FAULT_KINDS[kind].params if ps.name in fault.params]
    frames = multiframe(codec, "FAULT_INJECT", secrets.randbelow(16), {"kind": fault.code, "delay": fault.start},
                        values)
    return _to(frames, codec, "FAULT_INJECT", node), fault


def command_frame(codec: Codec, what: str, command: str, target: str, node: int | None) -> can.Message:
    """CTRL_COMMAND ``command`` (CLEAR, ESTOP) for ``target``, to ``node`` or to all."""
    if target not in TARGETS:
        raise BadParameter(f"{what}: target: {target!r} is not allowed (allowed: {', '.join(TARGETS)})")
    return codec.encode("CTRL_COMMAND", to=ALL_NODES if node is None else node,
                        command=codec.choice_code("CTRL_COMMAND", "command", command.upper()),
                        target=codec.choice_code("CTRL_COMMAND", "target", target.upper()))
