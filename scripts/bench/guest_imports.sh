#!/usr/bin/env bash
# Process start-up in the guest, with and without guest-cache.sh's cached mounts, one
# after the other in the same run: a bare interpreter, `import can`, the daemon's and the
# drive's modules, and a tool (`smofc status --help`), each REPS times. Prints JSON.
#   scripts/bench/guest_imports.sh [REPS]      (default 4; boots the guest twice)
set -euo pipefail
cd "$(dirname "$0")/../.."
reps=${1:-4}
probe=$(mktemp)
cat > "$probe" <<EOP
cd $PWD
t() { local s=\$(date +%s%N); "\$@" >/dev/null 2>&1; echo "\$(( (\$(date +%s%N) - s) / 1000000 ))"; }
for what in "-c pass" "-c import\ can" "-c import\ smofc_daemon.daemon.loop,hw.drive" "-m smofc.cli status --help"; do
  ms=""
  for r in \$(seq $reps); do eval "ms+=\"\\\$(t .venv/bin/python \$what) \""; done
  echo "@@ \$what: \$ms"
done
EOP
declare -A res
for cache in 1 0; do
  res[$cache]=$(SMOFC_VM_CACHE=$cache bash scripts/vm/run.sh bash "$probe" 2>/dev/null | grep '^@@' || true)
done
rm -f "$probe"
python3 - "${res[1]}" "${res[0]}" <<'EOP'
import json, statistics, sys
def parse(text):
    out = {}
    for line in text.splitlines():
        what, ms = line[3:].split(": ")
        out[what] = [int(x) for x in ms.split()]
    return out
cached, uncached = parse(sys.argv[1]), parse(sys.argv[2])
rows = {w: {"cached_ms": cached[w], "uncached_ms": uncached.get(w),
            "median_ratio_uncached_over_cached": round(statistics.median(uncached[w]) / statistics.median(cached[w]), 2)}
        for w in cached if w in uncached}
print(json.dumps({"where": "guest (emulated, scripts/vm/run.sh)", "rows": rows}, indent=2))
EOP
