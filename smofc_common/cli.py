"""Shared command-line plumbing: one-line errors and exit code 2 for bad input."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any, NoReturn


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line and exits 2."""

    def error(self, message: str) -> NoReturn:
        # argparse's "argument --x: invalid choice: 'v' (choose from 'a', 'b')" in the words
        # of every other bad value here: the option, the value, what is allowed
        m = re.fullmatch(r"argument (\S+?): invalid choice: (.+) \(choose from (.+)\)", message)
        if m:
            allowed = ", ".join(c.strip().strip("'") for c in m.group(3).split(","))
            message = f"{m.group(1)}: {m.group(2)} is not allowed (allowed: one of {allowed})"
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(2)


def renamed(p: argparse.ArgumentParser, old: str, new: str) -> None:
    """``old`` is refused with one line naming ``new`` (exit 2): the CLIs say one thing one
    way, and a script written for the old name learns the new one."""

    class _Renamed(argparse.Action):
        def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                     option_string: str | None = None) -> None:
            parser.error(f"{old}: renamed {new}")

    p.add_argument(old, action=_Renamed, nargs="?", help=argparse.SUPPRESS)


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    sys.stderr.write(f"{prog}: error: {message}\n")
    raise SystemExit(code)


def add_can_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can-interface", metavar="NAME", help="python-can interface (overrides can.interface of the "
                                                           "config)")
    p.add_argument("--can-channel", metavar="CHANNEL", help="python-can channel (overrides can.channel of the config)")


def can_kwargs(section: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    out = dict(section)
    if getattr(args, "can_interface", None):
        out["interface"] = args.can_interface
    if getattr(args, "can_channel", None):
        out["channel"] = args.can_channel
    return out


def load_with_can(cls: type, args: argparse.Namespace) -> Any:
    """Load config ``cls`` from ``args.config`` (None: built-in) with --can-* applied, and
    ``--preset`` (if the command has it) as ``core.preset``."""
    import dataclasses

    from smofc_common.config import ConfigError, from_dict, load, load_yaml

    preset = getattr(args, "preset", None)
    if preset is None:
        cfg = load(cls, args.config)
    else:
        data = load_yaml(args.config) if args.config else {}
        core = data.get("core") or {}
        if not isinstance(core, dict):
            raise ConfigError(f"{args.config}: core: {core!r} is not allowed (allowed: a mapping)")
        data["core"] = {**core, "preset": preset}
        try:
            cfg = from_dict(cls, data)
        except ConfigError as exc:
            raise ConfigError(f"{args.config}: {exc}" if args.config else str(exc)) from None
    cfg = dataclasses.replace(cfg, can=can_kwargs(cfg.can, args))
    cfg.validate("")
    return cfg
