"""``smofc``: one console script, one subcommand per job.

Each subcommand lives in its own module and registers itself through ``add_parser``;
this file only dispatches.
"""

from __future__ import annotations

import logging
import sys

from smofc_common import compiled
from smofc_common.cli import OneLineParser
from smofc_common.config import ConfigError

# command -> the module that registers it: only the module of the command asked for is
# imported, so `smofc status` does not pay for the plant's numpy or the sweep's Dask
# (a tool's start is ~40x slower in the SocketCAN guest, where it counts).
SUBCOMMANDS = {
    "drive": "hw.drive_cli",
    "inject": "smofc.tools.inject_cli",
    "sim": "smofc.sim.sim_cli",
    "run": "smofc_daemon.daemon.run_cli",
    "status": "smofc.tools.tools_cli",
    "ref": "smofc.tools.tools_cli",
    "clear": "smofc.tools.tools_cli",
    "estop": "smofc.tools.tools_cli",
    "view": "smofc_daemon.telemetry.view_cli",
    "identify": "smofc_daemon.identify.cli",
    "experiment": "smofc.experiments.experiment_cli",
    "sweep": "smofc.sweep.sweep_cli",
}


def _command_in(argv: list[str]) -> str | None:
    """The subcommand argv names (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in SUBCOMMANDS else None
    return None


def build_parser(argv: list[str] | None = None) -> OneLineParser:
    """The parser for argv's command, or with every command (for ``smofc --help``, no
    command or a misspelt one, so argparse lists them all)."""
    import importlib

    p = OneLineParser(prog="smofc", description="Fault-resilient DC servo speed control over CAN.")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    command = _command_in(argv) if argv is not None else None
    modules = [SUBCOMMANDS[command]] if command else list(dict.fromkeys(SUBCOMMANDS.values()))
    for module in modules:
        importlib.import_module(module).add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    bad = compiled.problem()  # SMOFC_CORE asks for what this process cannot run
    if bad:
        sys.stderr.write(f"smofc: {bad}\n")
        return 2
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        sys.stderr.write(f"smofc {args.command}: config error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
