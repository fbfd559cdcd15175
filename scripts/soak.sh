#!/usr/bin/env bash
# Soak the full real-time stack: scripts/soak.sh MINUTES [--every S]. Prints JSON
# (cycles, overruns, missed samples, detections against injections, RSS and descriptors
# at start and end). Sets itself up like the other scripts.
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: scripts/soak.sh MINUTES [--every SECONDS] [--out DIR]" >&2
  exit 2
fi
MINUTES="$1"; shift
source "$(dirname "$0")/_env.sh"
exec .venv/bin/python scripts/soak.py --minutes "$MINUTES" "$@"
