#!/usr/bin/env bash
# Three axes on one bus: three simulated drives (smofc drive --node 1|2|3) and one
# controller for all (configs/axes3.yaml) on the local bus; an abrupt sensor fault on node 2
# only, then node 3's drive killed: with loop.stop_together (the default) every axis stops.
# The whole bus is recorded to out/demo-axes/run.log (decode it with smofc_protocol/imdu.dbc,
# the DBC of nodes 1..8). Ctrl-C stops every process this script started.
set -euo pipefail
SMOFC_EXTRAS=test
source "$(dirname "$0")/_env.sh"
OUT=${OUT:-out/demo-axes}
mkdir -p "$OUT"
export SMOFC_BUS_DIR=${SMOFC_BUS_DIR:-$(mktemp -d /tmp/smofc-demo-axes-XXXX)}
source "$(dirname "$0")/_procs.sh"
rm -f "$OUT/run.log"
python -m can.logger -i localbus -c imdu -f "$OUT/run.log" >/dev/null 2>&1 &
pids+=($!)
declare -A drive
for n in 1 2 3; do
  smofc drive --node "$n" 2> "$OUT/drive$n.log" &
  drive[$n]=$!
  pids+=($!)
done
sleep 1
smofc run --config configs/axes3.yaml --stats-json "$OUT/stats.json" 2> "$OUT/daemon.log" &
daemon=$!
pids+=($daemon)
echo "three axes up (bus dir $SMOFC_BUS_DIR): 100, 200 and -150 rpm ..."
sleep 6
smofc status || true
echo
echo "an abrupt fault on node 2 only"
smofc inject abrupt --node 2
sleep 2
smofc status || true
echo
echo "node 3's drive killed"
kill -KILL "${drive[3]}"
sleep 1
smofc status || true
kill -TERM "$daemon"; wait "$daemon" || true
cleanup
pids=()
echo
echo "recordings: $OUT/run.log (CAN), $OUT/stats.json (every axis's counters)   logs: $OUT/*.log"
