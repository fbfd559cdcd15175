#!/usr/bin/env bash
# The main job on the embedded defaults: the local bus, the simulated drive and the
# controller daemon; the paper's ramp to 100 rpm, an incipient sensor fault (Sf 0.3 1/s,
# U 1 rpm/s), detection and reconfiguration, then a short table. The whole bus is
# recorded to out/demo/run.log (python-can's logger; decode it with smofc_protocol/imdu.dbc), the
# controller's signals to out/demo/demo.rrd (open it with: smofc view out/demo/demo.rrd).
# Ctrl-C stops every process this script started.
set -euo pipefail
SMOFC_EXTRAS=test
source "$(dirname "$0")/_env.sh"
OUT=${OUT:-out/demo}
CONFIG=${CONFIG:-configs/demo.yaml}  # the daemon's (scripts/bench/demo_stops.py runs variants)
DRIVE_CONFIG=${DRIVE_CONFIG:-}        # the drive's (default: its built-in defaults)
mkdir -p "$OUT"
export SMOFC_BUS_DIR=${SMOFC_BUS_DIR:-$(mktemp -d /tmp/smofc-demo-XXXX)}
source "$(dirname "$0")/_procs.sh"
rm -f "$OUT/run.log" "$OUT/demo.rrd"
python -m can.logger -i localbus -c imdu -f "$OUT/run.log" >/dev/null 2>&1 &
pids+=($!)
smofc drive ${DRIVE_CONFIG:+--config "$DRIVE_CONFIG"} 2> "$OUT/drive.log" &
pids+=($!)
sleep 1
smofc run --config "$CONFIG" --rerun "save=$OUT/demo.rrd" 2> "$OUT/daemon.log" &
daemon=$!
pids+=($daemon)
echo "stack up (bus dir $SMOFC_BUS_DIR); ramp to 100 rpm ..."
sleep 5
smofc status || true
echo "injecting an incipient fault: Sf = 0.3 1/s, U = 1 rpm/s"
smofc inject incipient --slope 0.3 --u 1
sleep 8
smofc status || true
kill -TERM "$daemon"; wait "$daemon" || true
sleep 1  # the telemetry process writes its last batch
cleanup
pids=()
echo
python scripts/demo_report.py "$OUT/run.log" --json "$OUT/report.json"
echo "recordings: $OUT/run.log (CAN) and $OUT/demo.rrd (smofc view $OUT/demo.rrd)   logs: $OUT/drive.log $OUT/daemon.log"
