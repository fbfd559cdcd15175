"""``smofc``: one console script, one subcommand per job.

Each subcommand lives in its own module and registers itself through ``add_parser``;
this file only dispatches.
"""

from __future__ import annotations

import logging
import sys

from smofc_common.cli import OneLineParser
from smofc_common.config import ConfigError

# (name, module): imported lazily so `smofc inject` does not pay for the plant's imports.
SUBCOMMANDS = (
    ("drive", "hw.drive_cli"),
    ("inject", "hw.inject_cli"),
    ("sim", "smofc.sim.sim_cli"),
    ("run", "smofc_daemon.daemon.run_cli"),
    ("status/ref/clear/estop", "smofc_daemon.daemon.tools_cli"),
    ("view", "smofc_daemon.telemetry.view_cli"),
    ("identify", "smofc_daemon.identify.cli"),
    ("experiment", "smofc.experiments.experiment_cli"),
    ("sweep", "smofc.sweep.sweep_cli"),
)


def build_parser() -> OneLineParser:
    import importlib

    p = OneLineParser(prog="smofc", description="Fault-resilient DC servo speed control over CAN.")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    for name, module in SUBCOMMANDS:
        importlib.import_module(module).add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
