"""What the tool shells share: the bus a tool opens, and a client error as its exit."""

from __future__ import annotations

import argparse
from typing import Any, NoReturn

from smofc_common.cli import add_can_overrides, can_kwargs, fail
from smofc_common.config import ConfigError, load_yaml


def add_bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML whose can: section names the bus (default: local bus 'imdu')")
    add_can_overrides(p)


def can_section(args: argparse.Namespace) -> dict[str, Any]:
    """The ``can:`` section of ``--config`` (default: the local bus 'imdu'), ``--can-*`` over it."""
    from smofc_common.config import DEFAULT_CAN, check_can_section

    section: Any = dict(DEFAULT_CAN)
    if getattr(args, "config", None):
        data = load_yaml(args.config)
        section = data.get("can", section)
        if not isinstance(section, dict):
            raise ConfigError(f"{args.config}: can: {section!r} is not allowed (allowed: a mapping of can.Bus keyword "
                              "arguments)")
        check_can_section(section)
    return can_kwargs(section, args)


def client(args: argparse.Namespace) -> Any:
    from smofc.client import Client

    return Client(can_section(args))


def exit_for(prog: str, exc: Exception) -> NoReturn:
    """A client error as the tool's one line: a bad value exits 2, what the bus did 1."""
    from smofc.client import BadParameter

    fail(prog, str(exc), code=2 if isinstance(exc, BadParameter) else 1)
