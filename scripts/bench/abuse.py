"""The loop's timing under abuse, next to the same loop unabused, in one run (JSON).

a flood of 10,000 frames/s on IDs the stack does not use must cause no overrun;
under a live fuzz of every ID the SYNC rate must stay within 1 %. For each variant the
real stack runs for the same time (interleaved repetitions; this VM drifts): alone, beside
the flood generator sending on another channel (its CPU cost alone), beside a flood of
unused IDs on the stack's channel, beside a random-frame fuzz of every ID. Reported: ticks actually
run against the periods elapsed (the SYNC rate), overruns (and those of our own
execution), wake-up p99, samples missed.

``--malformed`` instead: the stack with its default configs, beside 4,000
malformed frames/s (random payloads of a wrong length) on the IDs the stack consumes,
against the same generator sending to another channel (its CPU cost alone), interleaved;
target: the SYNC rate lower by less than 1 %.

Usage: python scripts/bench/abuse.py [--seconds 10] [--reps 2] [--malformed]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loop_timing import stack  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def fuzzer(ids: str, rate: float, tmp: Path, tag: str, channel: str = "bench", extra: tuple = ()):
    def run(seconds: float) -> dict:
        rep = tmp / f"{tag}.json"
        subprocess.run([sys.executable, str(ROOT / "scripts" / "fuzz_bus.py"), "--channel", channel, "--ids", ids,
                        "--rate", str(rate), "--frames", str(int(rate * seconds)), "--report", str(rep), *extra],
                       check=True, cwd=ROOT, env=_env(tmp, tag))
        r = json.loads(rep.read_text())
        return {"frames": r["frames"], "rate": r["rate"], "bus": r["bus"]}
    return run


def _env(tmp: Path, tag: str) -> dict:
    import os

    return {**os.environ, "SMOFC_BUS_DIR": str(tmp / f"bus-{tag}")}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--malformed", action="store_true", help="wrong-length frames on the used IDs instead (module "
                                                             "docstring)")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="smofc-abuse-"))
    if a.malformed:
        return malformed(a.seconds, a.reps, tmp)
    # flood_elsewhere: the same generator on another channel (no receiver): its CPU cost
    # without its frames; flood_unused minus flood_elsewhere is what the frames cost
    runs: dict[str, list] = {"alone": [], "flood_elsewhere_10k": [], "flood_unused_10k": [], "fuzz_all_10k": []}
    for rep in range(a.reps):
        for name in runs:
            tag = f"{name}-{rep}"
            beside = None
            if name == "flood_unused_10k":
                beside = fuzzer("unused", 10000, tmp, tag)
            elif name == "flood_elsewhere_10k":
                beside = fuzzer("unused", 10000, tmp, tag, channel="elsewhere")
            elif name == "fuzz_all_10k":
                beside = fuzzer("all", 10000, tmp, tag)
            r = stack(a.seconds, 0, 0.002, 0.0012, tmp, tag, beside=beside)
            s = r["smofc"] if "smofc" in r else r
            periods = s["ticks"] + s["missed_cycles"]
            runs[name].append(
                {
                    "ticks": s["ticks"],
                    "periods": periods,
                    "sync_rate_ratio": round(s["ticks"] / periods, 4),
                    "overruns": s["overruns"],
                    "overruns_exec": s["overruns_exec"],
                    "wake_p99_us": s["wake"]["p99_us"],
                    "missed_samples": s["missed_samples"],
                    "abuse": r.get("beside"),
                }
            )
    med = {n: {k: statistics.median(x[k] for x in rs) for k in ("sync_rate_ratio", "overruns", "overruns_exec",
                                                                 "wake_p99_us", "missed_samples")}
           for n, rs in runs.items()}
    print(json.dumps({"seconds": a.seconds, "reps": a.reps, "median": med, "runs": runs,
                      "targets": {"flood: overruns_exec": 0, "fuzz: sync rate within 1 % of alone": True}}, indent=2))
    return 0


def malformed(seconds: float, reps: int, tmp: Path) -> int:
    """Default configs, 4,000 wrong-length frames/s on the consumed IDs vs elsewhere."""
    import threading

    import floor  # noqa: E402 - scripts/bench is on the path

    runs: dict[str, list] = {"generator_elsewhere_4k": [], "malformed_used_4k": []}
    for rep in range(reps):
        for name in runs:
            tag = f"{name}-{rep}"
            ch = "elsewhere" if name.startswith("generator") else "imdu"
            gen = fuzzer("used", 4000, tmp, tag, channel=ch, extra=("--wrong-length", "--send-timeout", "0"))
            out: dict = {}
            # the generator starts once the daemon is in its loop, and stops before it
            th = threading.Timer(2.5, lambda out=out, gen=gen: out.update(gen(seconds - 4.0)))
            th.start()
            st = floor.stack(seconds, 2000, tmp, tag)
            th.join()
            periods = st["ticks"] + st["missed_cycles"]
            runs[name].append({"ticks": st["ticks"], "periods": periods, "sync_rate": round(st["ticks"] / periods, 5),
                               "missed_rate": st["missed_rate"], "overrun_rate": st["overrun_rate"],
                               "safe_stops": st["safe_stops"], "generator": out,
                               "codec_errors": {"daemon": st["codec_errors"],
                                                "drive": (st["drive"] or {}).get("codec_errors")}})
    med = {n: {k: statistics.median(x[k] for x in rs) for k in ("sync_rate", "missed_rate", "overrun_rate")}
           for n, rs in runs.items()}
    ratio = med["malformed_used_4k"]["sync_rate"] / med["generator_elsewhere_4k"]["sync_rate"]
    print(json.dumps({"seconds": seconds, "reps": reps, "median": med, "runs": runs,
                      "sync_rate_ratio": round(ratio, 5), "target": "sync_rate_ratio >= 0.99",
                      "met": ratio >= 0.99}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
