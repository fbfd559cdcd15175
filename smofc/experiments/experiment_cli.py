"""``smofc experiment paper --out DIR``: the paper's Sec. IV, reproduced and compared."""

from __future__ import annotations

import json
from pathlib import Path

from smofc_common.cli import fail, renamed


def add_parser(sub) -> None:
    p = sub.add_parser("experiment", help="reproduce the paper's experiments (report, figures, results.json)",
                       description="Run an experiment set in lockstep on a Dask LocalCluster of every core (or "
                                   "--scheduler ADDRESS). paper: the paper's Sec. IV, writing "
                                   "DIR/report.md, one PNG per experiment, DIR/results.json and DIR/recordings/*.rrd; "
                                   "robustness: "
                                   "DIR/robustness.md, heat maps, the trade-off figure and DIR/robustness.json.")
    p.add_argument("which", choices=["paper", "robustness"],
                   help="paper: the paper's Sec. IV; robustness: the default against the paper preset on a grid "
                        "of plant errors and profiles, and each detector's false-alarm / delay trade-off")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/WHICH)")
    p.add_argument("--quick", action="store_true", help="a reduced sweep (3 slopes x 2 seeds, 72 s of false-alarm "
                                                        "run, no recordings): for tests, not for the numbers")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the Dask LocalCluster (default: all "
                                                            "cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://HOST:8786 "
                                                          "(as smofc sweep does)")
    renamed(p, "--jobs", "--workers")
    p.set_defaults(func=_run)


def _run(args) -> int:
    args.out = args.out or f"out/{args.which}"

    if args.workers is not None and args.workers < 1:
        fail("smofc experiment", f"--workers: {args.workers} is out of range (allowed: >= 1)")
    if args.which == "robustness":
        from smofc.experiments import robustness as R

        r = R.run(Path(args.out), R.QUICK if args.quick else R.Plan(), args.workers, args.scheduler)
        print(json.dumps({"out": args.out, "totals": r["totals"], "wall_seconds": r["wall_seconds"]}))
        return 0
    from smofc.experiments.paper import QUICK, Plan, run

    r = run(Path(args.out), QUICK if args.quick else Plan(), args.workers, args.scheduler)
    print(json.dumps({"out": args.out, "u_rpm_s": r["calibration"]["u_rpm_s"], "wall_seconds": r["wall_seconds"]}))
    return 0
