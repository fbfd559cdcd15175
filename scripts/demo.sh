#!/usr/bin/env bash
# The main job on the embedded defaults: local bus, the simulated drive, a short run.
# Ctrl-C stops every process this script started.
set -euo pipefail
SMOFC_EXTRAS=test
source "$(dirname "$0")/_env.sh"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done; }
trap cleanup EXIT INT TERM
smofc drive 2> >(sed 's/^/[drive] /' >&2) &
pids+=($!)
sleep 1.5
python scripts/demo_open_loop.py "$@"
