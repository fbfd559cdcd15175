"""``smofc sim``: run a scenario in lockstep, as fast as the machine goes."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from smofc_common.cli import fail
from smofc_common.config import ConfigError


def add_parser(sub) -> None:
    from smofc.sim.scenario import BUILTIN
    from smofc_common.cli import renamed
    from smofc_daemon.core.presets import PRESETS

    p = sub.add_parser(
        "sim",
        help="run a scenario in lockstep (plant + control core in one process, no sleeping)",
        description="Run a scenario deterministically and faster than real time. Built-in scenarios: "
        + ", ".join(BUILTIN) + ". Writes DIR/signals.csv and DIR/summary.json.",
    )
    p.add_argument("scenario", metavar="NAME|FILE.yaml", help="built-in name or a YAML file (may say base: NAME)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key, e.g. fault.at_s=5 fdi.threshold_rpm=12 plant.r_scale=1.2 (repeatable)")
    p.add_argument("--config", metavar="FILE", help="a daemon config whose core: section (the model, gains, "
                                                  "detector: e.g. smofc identify's identified.yaml) goes over the "
                                                  "scenario's, before --preset and --set")
    p.add_argument("--preset", choices=list(PRESETS), help="core preset before the --set keys (default: robust)")
    p.add_argument("--seed", type=int, help="random seed of the drive's sensors")
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds")
    p.add_argument("--out", default="out/sim", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="run even if the observer gains fail their start-up check")
    p.add_argument("--rerun", metavar="SPEC", default="off",
                   help="also send the signals to Rerun: off, spawn, connect[=URL], serve[=HOST], save=FILE.rrd "
                        "(default: %(default)s)")
    renamed(p, "--scenario", "the first argument: smofc sim NAME|FILE.yaml")
    p.set_defaults(func=_run)


def build(args) -> "object":
    from smofc.sim.scenario import load_scenario, set_key

    core = None
    if getattr(args, "config", None):
        from smofc_common.config import load_yaml

        core = load_yaml(args.config).get("core") or {}
        if not isinstance(core, dict):
            raise ConfigError(f"{args.config}: core: {core!r} is not allowed (allowed: a mapping)")
    sc = load_scenario(args.scenario, preset=args.preset, core=core)
    for item in args.set:
        key, eq, raw = item.partition("=")
        if not eq or not key:
            raise ConfigError(f"--set: {item!r} is not allowed (allowed: KEY=VALUE)")
        sc = set_key(sc, key.strip(), raw)
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError(f"--seed: {args.seed} is out of range (allowed: an integer >= 0)")
        sc = dataclasses.replace(sc, seed=args.seed)
    if args.duration is not None:
        sc = set_key(sc, "duration_s", str(args.duration))
    sc.validate("")
    return sc


def _run(args) -> int:
    from smofc_daemon.core.observer import check_gains
    from smofc.sim.lockstep import simulate, write_outputs

    from smofc_daemon.telemetry.rerun_sink import Spec, SpecError

    try:
        spec = Spec.parse(args.rerun)
    except SpecError as exc:
        fail("smofc sim", f"--rerun: {exc}")
    sc = build(args)  # a ConfigError (fault parameters included) is one line, exit 2
    axes = sc.axis_scenarios()
    for node, one in axes:
        problems = check_gains(one.core.model, one.core.observer)
        where = f"axis {node}: " if sc.axes else ""
        if problems:
            if not args.force:
                fail("smofc sim", where + problems[0] + " (use --force to run anyway)")
            for pr in problems:
                sys.stderr.write(f"smofc sim: warning: {where}{pr}\n")
    keep = ("scenario", "fault_at_s", "detected_at_s", "detection_delay_s", "detections", "false_alarms",
            "estimate_rms_rpm", "tracking_rms_rpm", "max_speed_error_rpm", "sim_seconds", "wall_seconds",
            "realtime_factor")
    results = []
    for node, one in axes:
        res = simulate(one)
        # one axis: DIR itself; several: DIR/axis<node>/ each
        write_outputs(res, args.out if not sc.axes else str(Path(args.out) / f"axis{node}"))
        results.append((node, res))
    if spec.mode != "off":
        from smofc_daemon.telemetry.rerun_sink import record_simulation

        record_simulation([res for _n, res in results], spec, nodes=tuple(n for n, _r in results))
    if not sc.axes:
        print(json.dumps({k: results[0][1].summary.get(k) for k in keep}))
    else:
        print(json.dumps({"axes": [{"node": n, **{k: r.summary.get(k) for k in keep}} for n, r in results]}))
    return 0 if all(r.summary["finite"] for _n, r in results) else 1
