"""Shared command-line plumbing: one-line errors and exit code 2 for bad input."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line and exits 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(2)


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    sys.stderr.write(f"{prog}: error: {message}\n")
    raise SystemExit(code)


def add_can_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can-interface", metavar="NAME", help="python-can interface (overrides can.interface of the config)")
    p.add_argument("--can-channel", metavar="CHANNEL", help="python-can channel (overrides can.channel of the config)")


def can_kwargs(section: dict, args: argparse.Namespace) -> dict:
    out = dict(section)
    if getattr(args, "can_interface", None):
        out["interface"] = args.can_interface
    if getattr(args, "can_channel", None):
        out["channel"] = args.can_channel
    return out


def load_with_can(cls: type, args: argparse.Namespace):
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
