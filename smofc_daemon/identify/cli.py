"""``smofc identify``: commission a motor over the bus and write the configuration the
controller runs on.

Two runs of the daemon's real-time shell (``loop.Daemon``, the node's supervision and
all): the open-loop experiments (:mod:`smofc_daemon.identify.experiments`), then, on
the identified model, a fault-free closed-loop stretch of the control core whose
residual sets the detector's allowance. Between and after them the motor is at 0 V with
the drive disabled.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import time
from pathlib import Path

from smofc_common.cli import add_can_overrides, fail, load_with_can
from smofc_daemon.identify.limits import Limits

PROG = "smofc identify"
#: how long the bus is listened to for another SYNC master before anything is sent, s
LISTEN_S = 0.5
#: the closed-loop stretch: the speed (fraction of the top speed) and its length, s
STRETCH_FRACTION = 0.3
STRETCH_S = 9.0


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="commission a motor: measure R, L, Kb = Kt, J, B, Tc over the bus and write "
                                        "the configuration the controller runs on",
                       description="Runs as the bus's SYNC master against the drive (refused if another master is "
                                   "on the bus): standstill current holds (R), voltage steps (L), steady speeds in "
                                   "both directions (Kb = Kt, B, Tc) and their transients (J), then a fault-free "
                                   "closed-loop stretch on the identified model (the detector's allowance). Writes "
                                   "DIR/identification.json, DIR/identified.yaml and DIR/report.md.")
    from smofc_protocol.addressing import add_node

    add_node(p, 1, "the drive to commission (its node ID); its identified.yaml is that axis's core:")
    p.add_argument("--config", metavar="FILE", help="daemon YAML config: the bus and the model's first guesses "
                                                  "(default: built-in = configs/default.yaml)")
    p.add_argument("--out", metavar="DIR", default="out/identify", help="output directory (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="also print identification.json (the fits, their intervals, "
                                                       "the limits) on stdout")
    p.add_argument("--dry-run", action="store_true", help="measure and report; do not write identified.yaml")
    d = Limits()
    p.add_argument("--max-current", type=float, default=d.max_current, metavar="A",
                   help="never beyond +-A (default: %(default)s)")
    p.add_argument("--max-voltage", type=float, default=d.max_voltage, metavar="V",
                   help="never beyond +-V (default: %(default)s)")
    p.add_argument("--max-speed", type=float, default=d.max_speed_rpm, metavar="RPM",
                   help="never beyond +-RPM (default: %(default)s)")
    add_can_overrides(p)
    p.set_defaults(func=_run)


def _limits(args, cfg):

    m = cfg.core.model
    for name, val, hi, why in (("--max-current", args.max_current, m.max_current_a, "core.model.max_current_a"),
                               ("--max-voltage", args.max_voltage, m.max_voltage_v, "core.model.max_voltage_v"),
                               ("--max-speed", args.max_speed, cfg.loop.max_speed_rpm, "loop.max_speed_rpm")):
        if not (val > 0.0) or val > hi:
            fail(PROG, f"{name}: {val:g} is out of range (allowed: > 0 and <= {hi:g}, the config's {why})")
    return Limits(args.max_current, args.max_voltage, args.max_speed)


def other_master(can_kwargs: dict, seconds: float = LISTEN_S) -> str | None:
    """Listen without sending: the name of a frame only a SYNC master sends, if one is heard."""
    import can

    from smofc_protocol.protocol import Codec

    from smofc_protocol.addressing import base_of

    # any node's: a master of any axis paces the bus with its SYNC
    bases = {Codec().bases[n]: n for n in ("SYNC", "CTRL_HEARTBEAT", "VOLTAGE_CMD")}
    bus = can.Bus(**can_kwargs)
    try:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            msg = bus.recv(left)
            if msg is not None and not msg.is_extended_id and base_of(msg.arbitration_id) in bases:
                return bases[base_of(msg.arbitration_id)]
    finally:
        bus.shutdown()
    return None


class _Shell:
    """The daemon's shell around a node whose core is ``core``; stops when the core says so."""

    def __init__(self, cfg, bus, core, wait_drive_s: float = 3.0, node_id: int = 1):
        from smofc_daemon.daemon.loop import Daemon
        from smofc_daemon.daemon.node import ControllerNode
        from smofc_daemon.daemon.supervision import INIT, REASONS, SAFE_STOP, WAIT_DRIVE

        node = ControllerNode(cfg, core_factory=lambda _c: core, node=node_id)
        daemon = Daemon(cfg, bus, node=node)
        shell_tick = daemon.tick
        started = time.monotonic()
        self.reason: str | None = None

        def tick(k: int, deadline_ns: int) -> None:
            shell_tick(k, deadline_ns)
            if node.state == SAFE_STOP:
                self.reason = self.reason or f"SAFE_STOP: {REASONS[node.reason]} (0 V, drive disabled)"
                daemon.stop_requested = True
            elif node.state in (INIT, WAIT_DRIVE) and time.monotonic() - started > wait_drive_s:
                self.reason = f"no drive answered within {wait_drive_s:g} s (is `smofc drive` on {cfg.can}?)"
                daemon.stop_requested = True
            elif core.failed is not None or core.finished:
                daemon.stop_requested = True

        daemon.tick = tick
        self.daemon, self.node, self.core = daemon, node, core

    def run(self) -> None:
        self.daemon.run()  # ends in safe_shutdown: 0 V, enable off


def _run(args) -> int:
    import can

    from smofc_common.rt import freeze_gc
    from smofc_daemon.daemon.config import DaemonConfig
    from smofc_daemon.daemon.node import CONSUMED
    from smofc_daemon.identify import derive, report
    from smofc_daemon.identify.analysis import analyse
    from smofc_daemon.identify.experiments import Experiments
    from smofc_daemon.identify.stretch import StretchCore, stretch_config
    from smofc_protocol.protocol import Codec

    cfg = load_with_can(DaemonConfig, args)
    limits = _limits(args, cfg)
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, auto_recover=False),
                              security=dataclasses.replace(cfg.security, accept_remote_reference=False,
                                                           accept_remote_commands=False))
    try:
        seen = other_master(cfg.can_kwargs)
    except Exception as exc:  # noqa: BLE001 - any interface error: one line
        fail(PROG, f"cannot open the bus {cfg.can}: {exc}", code=1)
    if seen is not None:
        fail(PROG, f"another SYNC master is on the bus ({seen} frames heard on {cfg.can}): stop it (smofc run?) "
                   "before commissioning; nothing was sent")
    stop = {"signal": None}
    shells: list[_Shell] = []

    def _stop(signum, _frame):
        stop["signal"] = signal.Signals(signum).name
        for s in shells:
            s.daemon.stop_requested = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    cfg.realtime.apply()
    bus = can.Bus(**{"can_filters": Codec(accept=CONSUMED, node=args.node).can_filters(), **cfg.can})

    def progress(msg: str) -> None:
        sys.stderr.write(f"{PROG}: {msg}\n")

    try:
        exp = Experiments(cfg.core, limits, progress)
        shell = _Shell(cfg, bus, exp, node_id=args.node)
        shells.append(shell)
        freeze_gc()
        t0 = time.monotonic()
        shell.run()
        motor_s = time.monotonic() - t0
        if stop["signal"]:
            fail(PROG, f"interrupted by {stop['signal']}: 0 V, drive disabled", code=1)
        if exp.failed or shell.reason or not exp.finished:
            fail(PROG, f"{exp.failed or shell.reason or 'stopped early'}; the motor is at 0 V, drive disabled", code=1)
        progress("fitting L, Kb = Kt, B, Tc, J")
        rec = exp.rec.arrays()
        report.save_recording(args.out, rec, exp)
        try:
            model = analyse(rec, exp.R, exp.V0, cfg.core.period_s, cfg.core.model.L)
        except ValueError as exc:
            fail(PROG, f"{exc} (the recording is in {args.out}/recording.npz); the motor is at 0 V", code=1)
        for k in ("R", "L", "Kb", "J", "B", "Tc"):
            e = getattr(model, k)
            lo, hi = e.interval
            progress(f"{k} = {e.value:.6g} [{lo:.6g}, {hi:.6g}]")
        w_top = max(abs(s[3]) for s in exp.steady)
        obs = derive.observer_gains(model, w_top, limits.max_current)
        pi = derive.pi_gains(model)
        cfg2, duration = stretch_config(cfg, model, obs, pi, limits, STRETCH_FRACTION * w_top, STRETCH_S)
        progress(f"closed loop on the identified model, {STRETCH_S:g} s at "
                 f"{cfg2.core.reference.speed_rpm:.0f} rpm (the detector's allowance)")
        core = StretchCore(cfg2.core, limits, duration)
        shell2 = _Shell(cfg2, bus, core, node_id=args.node)
        shells.append(shell2)
        t1 = time.monotonic()
        shell2.run()
        motor_s += time.monotonic() - t1
        if stop["signal"]:
            fail(PROG, f"interrupted by {stop['signal']}: 0 V, drive disabled", code=1)
        if core.failed or shell2.reason or not core.finished:
            fail(PROG, f"closed loop: {core.failed or shell2.reason or 'stopped early'}; the motor is at 0 V, drive "
                       "disabled", code=1)
        fdi = derive.detector(core.e_rpm(), core.e_f_rpm(), cfg.core.period_s)
        out = report.write(args.out, args.config, cfg, model, obs, pi, fdi, limits, motor_s, exp, core,
                           dry_run=args.dry_run)
        progress(f"wrote {', '.join(str(p) for p in out)} ({motor_s:.1f} s of motor time)")
        if args.json:  # what a script reads: identification.json itself, on stdout
            ident = json.loads((Path(args.out) / "identification.json").read_text())
            sys.stdout.write(json.dumps(ident) + "\n")  # one line
        return 0
    finally:
        bus.shutdown()


__all__ = ["add_parser", "other_master"]
