# Sourced by the demo scripts: every process they start goes into `pids` and is stopped
# (TERM, then reaped) when the script exits, Ctrl-C included.
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap cleanup EXIT
trap 'exit 130' INT TERM
