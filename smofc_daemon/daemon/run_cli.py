"""``smofc run``: the real-time controller daemon."""

from __future__ import annotations

import signal
import sys

from smofc_common.cli import add_can_overrides, fail, load_with_can, renamed
from smofc_daemon.core.presets import PRESETS


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the real-time controller daemon (SYNC master, observer, FDI, ITSM)",
                       description="Run the 500 Hz controller daemon on the bus. Default config: the robust "
                                   "preset's ramp-and-hold to 100 rpm (configs/default.yaml).")
    p.add_argument("--config", metavar="FILE", help="daemon YAML config (default: built-in = configs/default.yaml)")
    p.add_argument("--preset", choices=list(PRESETS), help="core preset (default: robust; paper: the paper's "
                                                           "settings); "
                                                         "keys of the config's core: section apply on top")
    p.add_argument("--force", action="store_true", help="start even if the observer gains fail their check")
    p.add_argument("--stats-json", metavar="FILE", help="write the loop's timing statistics and counters here at exit")
    p.add_argument("--rerun", metavar="SPEC", help="live view / recording: off, spawn, connect[=URL], serve[=HOST], "
                                                   "save=FILE.rrd (default: telemetry.rerun of the config, off)")
    add_can_overrides(p)
    renamed(p, "--timing-json", "--stats-json")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import can

    from smofc_common.rt import freeze_gc
    from smofc_common.sdnotify import Notifier
    from smofc_daemon.core.observer import check_gains
    from smofc_daemon.daemon.config import DaemonConfig
    from smofc_daemon.daemon.loop import Daemon

    cfg = load_with_can(DaemonConfig, args)
    if args.rerun is not None:
        from smofc_daemon.telemetry.rerun_sink import Spec, SpecError

        try:
            Spec.parse(args.rerun)
        except SpecError as exc:
            fail("smofc run", f"--rerun: {exc}")
        cfg.telemetry.rerun = args.rerun
    for i, (_node, axis) in enumerate(cfg.axis_configs()):
        where = f"axes[{i}].core." if cfg.axes else "core."
        problems = check_gains(axis.core.model, axis.core.observer)
        if problems and not args.force:
            fail("smofc run", where + problems[0] + " (use --force to run anyway)")
        for pr in problems:
            sys.stderr.write(f"smofc run: warning: {where}{pr}\n")
    from smofc_daemon.daemon.loop import can_filters

    try:
        bus = can.Bus(**{"can_filters": can_filters(cfg), **cfg.can})
    except Exception as exc:  # noqa: BLE001 - any interface error: say it in one line
        fail("smofc run", f"cannot open the bus {cfg.can}: {exc}", code=1)
    daemon = Daemon(cfg, bus, Notifier())

    def _stop(signum, _frame):
        daemon.stop_requested = True

    # before anything that takes time (the telemetry process starts in ~0.5 s): a SIGTERM
    # during start-up ends in the same safe shutdown, exit 0
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    telemetry = None
    if cfg.telemetry.rerun != "off":
        from smofc_daemon.telemetry.process import Telemetry

        tc = cfg.telemetry
        telemetry = Telemetry(tc.rerun, tc.capacity, tc.batch_s, tc.nice, cfg.can_kwargs, tc.sched_idle,
                              axes=tuple(n for n, _c in cfg.axis_configs()))
        telemetry.wait_ready(tc.ready_timeout_s, stop=lambda: daemon.stop_requested)
        daemon.attach_telemetry(telemetry)
    cfg.realtime.apply()
    freeze_gc()
    try:
        return daemon.run()
    finally:
        bus.shutdown()
        if telemetry is not None:
            telemetry.close()
        if args.stats_json:
            import json
            with open(args.stats_json, "w") as f:
                json.dump({"timing": daemon.timing.summary(), **daemon.stats(),
                           "ticks": daemon.ticks, "period_s": cfg.core.period_s,
                           "telemetry": telemetry.summary() if telemetry is not None else None}, f, indent=2)
