#!/usr/bin/env bash
# Inside the guest (virtme-ng's --exec): vcan0 up, then the command of run.sh.
out=$1
exec >>"$out/log" 2>&1
bash "$(dirname "$0")/guest-cache.sh" "$out"
bash "$(dirname "$0")/../setup-vcan.sh" vcan0 >/dev/null || { echo 97 > "$out/rc"; exit 0; }
bash "$(dirname "$0")/guest-rt.sh"
# SMOFC_VM_OUT: the one directory the guest may write that the host keeps
export SMOFC_GUEST=1 PYTHONDONTWRITEBYTECODE=1 SMOFC_VM_OUT="$out"
rc=0
bash -c "$(cat "$out/cmd")" || rc=$?
echo "$rc" > "$out/rc"
