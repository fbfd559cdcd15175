"""``smofc drive``: run the simulated IMDU drive node."""

from __future__ import annotations

from smofc_common.cli import add_can_overrides, load_with_can


def add_parser(sub) -> None:
    p = sub.add_parser("drive", help="run the simulated IMDU drive (plant + DS1104-like I/O) on the bus",
                       description="Run the simulated IMDU drive node: answers SYNC with encoder and current "
                                   "samples, applies VOLTAGE_CMD, honours FAULT_INJECT if allowed.")
    p.add_argument("--config", metavar="FILE", help="drive YAML config (default: built-in, same as configs/drive.yaml)")
    p.add_argument("--stats-json", metavar="FILE", help="write every counter (frames by kind, stale commands, "
                                                       "refusals) here at exit")
    add_can_overrides(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from hw.config import DriveConfig
    from hw.drive import run

    return run(load_with_can(DriveConfig, args), stats_json=args.stats_json)
