#!/usr/bin/env bash
# The three-axis stack in the SocketCAN guest (three drives and one daemon under SCHED_FIFO
# 70/80, the configs tests/test_socketcan_axes.py runs) for SECONDS, with ksoftirqd at normal
# priority and under SCHED_FIFO 90 alternately, RUNS pairs; a JSON line per run: missed
# samples, overruns, SAFE_STOPs, the drives' longest SYNC read and how long ksoftirqd waited
# to run. Inside the guest (its vcan0), e.g.
#   scripts/vm/run.sh bash scripts/bench/guest_softirq.sh [SECONDS [RUNS]]
# (the output in the run's directory, .vm/run.*/softirq.jsonl). The guest's own
# scripts put ksoftirqd at 90 before the tests; this sets it back for the normal runs.
set -u
cd "$(dirname "$0")/../.."
seconds=${1:-60}
runs=${2:-2}
out=${SMOFC_VM_OUT:?run inside the guest: scripts/vm/run.sh}
cfg=$out/softirq
mkdir -p "$cfg"
# the three-axis guest test's own configs (its period, windows and detector)
read -r drive_cfg daemon_cfg < <(.venv/bin/python -c "
from pathlib import Path
from tests.test_socketcan_axes import _config
print(_config(Path('$cfg'), 'drive.yaml', 'drive'), _config(Path('$cfg'), 'axes3.yaml', 'daemon'))")

ksoftirqd() { for p in $(pgrep ksoftirqd); do chrt "$@" "$p"; done; }
ks_wait_ns() { local s=0; for p in $(pgrep ksoftirqd); do s=$((s + $(cut -d' ' -f2 "/proc/$p/schedstat"))); done; echo $s; }

one() {
  local tag=$1 pids=() w0 w1
  for n in 1 2 3; do
    .venv/bin/python -m smofc.cli drive --config "$drive_cfg" --node "$n" > "$cfg/$tag-drive$n.log" 2>&1 &
    pids+=($!)
  done
  .venv/bin/python -m smofc.cli run --config "$daemon_cfg" --stats-json "$cfg/$tag-stats.json" \
    > "$cfg/$tag-daemon.log" 2>&1 &
  pids+=($!)
  # this shell under SCHED_FIFO 95 for its timing: at normal priority beside the stack it
  # slept 18 s for 0.5 s
  chrt -f 95 bash -c "until grep -q RUNNING '$cfg/$tag-daemon.log'; do sleep 1; done; sleep 20"
  w0=$(ks_wait_ns)
  chrt -f 95 sleep "$seconds"
  w1=$(ks_wait_ns)
  kill -TERM "${pids[@]}"
  chrt -f 95 bash -c "for p in ${pids[*]}; do while kill -0 \$p 2>/dev/null; do sleep 0.5; done; done" &
  local waiter=$!
  (sleep 60; kill -KILL "${pids[@]}" 2>/dev/null) &
  wait "$waiter"
  .venv/bin/python - "$cfg" "$tag" "$(( (w1 - w0) / 1000000 ))" "$seconds" <<'PY' >> "$out/softirq.jsonl"
import glob, json, re, sys
d, tag, wait_ms, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
s = json.load(open(f"{d}/{tag}-stats.json"))
lat = []
for f in sorted(glob.glob(f"{d}/{tag}-drive*.log")):
    m = re.search(r"SYNC read latency \{[^}]*'max_us': ([0-9.]+)", open(f).read())
    lat.append(round(float(m.group(1)) / 1000) if m else None)
missed = [a["counters"]["missed_samples"] for a in s["axes"]]
print(json.dumps({"run": tag, "ksoftirqd": tag.rstrip("0123456789"), "ticks": s["ticks"],
                  "missed_samples": missed, "missed_pct": round(100 * sum(missed) / len(missed) / s["ticks"], 2),
                  "overruns": s["timing"]["overruns"],
                  "safe_stops": [a["supervision"]["safe_stops"] for a in s["axes"]],
                  "drive_sync_read_max_ms": lat, "ksoftirqd_wait_ms": wait_ms, "seconds": seconds}))
PY
}

for i in $(seq 1 "$runs"); do
  ksoftirqd -o -p 0
  one "normal$i"
  ksoftirqd -f -p 90
  one "fifo$i"
done
cat "$out/softirq.jsonl"
