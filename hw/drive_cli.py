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
    p.add_argument("--node", type=int, metavar="N", help="this drive's node ID, 1..31 (default: drive.node, 1)")
    add_can_overrides(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json
    import signal

    import can

    from hw.config import DriveConfig
    from hw.drive import DriveNode
    from hw.drive_shell import DriveShell
    from smofc_common.cli import fail
    from smofc_common.rt import freeze_gc

    cfg = load_with_can(DriveConfig, args)
    if args.node is not None:
        import dataclasses

        from smofc_common.config import ConfigError, override

        try:
            cfg = dataclasses.replace(cfg, drive=override(cfg.drive, "node", str(args.node)))
        except ConfigError as exc:
            raise ConfigError(f"--{exc}") from None
    node = DriveNode(cfg)
    try:
        bus = can.Bus(**{"can_filters": node.codec.can_filters(), **cfg.can})
    except Exception as exc:  # noqa: BLE001 - any interface error: say it in one line
        fail("smofc drive", f"cannot open the bus {cfg.can}: {exc}", code=1)
    shell = DriveShell(cfg, bus, node=node)

    def _stop(signum, _frame):
        shell.stop_requested = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    cfg.realtime.apply()
    freeze_gc()
    try:
        return shell.run()
    finally:
        bus.shutdown()
        if args.stats_json:
            with open(args.stats_json, "w") as f:
                json.dump(shell.stats(), f, indent=2)
