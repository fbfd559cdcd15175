#!/usr/bin/env bash
# Run a command inside an emulated guest with Debian's stock kernel and vcan0 up.
#   scripts/vm/run.sh [--systemd] COMMAND...      e.g. scripts/vm/run.sh .venv/bin/python -m pytest -m vcan
# The guest sees this host's file system read-only (so the project's .venv runs as it
# is), with /tmp and /etc as overlays of its own; the command runs from the project's
# root as root with SMOFC_GUEST=1 in its environment; its output is streamed here and
# its exit code is ours. QEMU's own console goes to .vm/run.*/console.log.
# --systemd boots systemd as PID 1 and runs the command as a unit (guest-systemd.sh).
# SMOFC_VM_TIMEOUT (s, default 1500) bounds the whole guest.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
mode=exec
if [ "${1:-}" = "--systemd" ]; then mode=systemd; shift; fi
[ $# -gt 0 ] || { echo "usage: scripts/vm/run.sh [--systemd] COMMAND..." >&2; exit 2; }
# shellcheck source=setup.sh
source "$HERE/setup.sh"
out=$(mktemp -d "$VM_DIR/run.XXXXXX")
printf '%q ' "$@" > "$out/cmd"
: > "$out/log"
opts=(--disable-kvm --run "$KERNEL" --user root --cpus 2 --memory 3G --rwdir="$out" --cwd "$VM_ROOT")
# What Python reads on every start, exported once more read-only for guest-cache.sh to
# mount with the guest's page cache; their tags and places in $out/cache (a device per
# directory, not vng's --rodir: its kernel arguments overflow the command line's 2 KiB)
qopts="" i=0
: > "$out/cache"
while read -r dir subdirs; do
  qopts+=" -fsdev local,id=smofcc$i,path=$dir,security_model=none,readonly=on"
  qopts+=" -device virtio-9p-pci,fsdev=smofcc$i,mount_tag=smofc.c$i"
  echo "smofc.c$i $dir $subdirs" >> "$out/cache"
  i=$((i + 1))
done < <([ "${SMOFC_VM_CACHE:-1}" = 1 ] && vm_cached_dirs)  # SMOFC_VM_CACHE=0: none, to compare
# byte-compiled here (this host's environment may say PYTHONDONTWRITEBYTECODE): the
# guest's Python, ~17x slower, would compile the project's modules on every start
(cd "$VM_ROOT" && PYTHONDONTWRITEBYTECODE= .venv/bin/python -m compileall -q $VM_PACKAGES >/dev/null) || true
if [ "$mode" = exec ]; then
  opts+=(--exec "bash $HERE/guest-exec.sh $out")
else
  opts+=(--systemd --append "$(bash "$HERE/guest-systemd.sh" --cmdline "$out")")
fi
opts+=(--qemu-opts "$qopts")  # vng wants it last
t0=$(date +%s)
hide=()
if [ "$mode" = systemd ]; then
  # an empty /tmp for the guest (empty-tmp.sh says why); not where the project itself
  # lies under /tmp, which the guest must see
  case "$VM_ROOT/" in
    /tmp/*) echo "scripts/vm/run.sh: the project is under /tmp: the guest's boot walks this host's /tmp" >&2 ;;
    *) hide=(unshare -m --propagation private bash "$HERE/empty-tmp.sh") ;;
  esac
fi
"${hide[@]}" timeout "${SMOFC_VM_TIMEOUT:-1500}" "$VNG" "${opts[@]}" </dev/null >"$out/console.log" 2>&1 &
vm=$!  # timeout itself (unshare and empty-tmp.sh exec into it): its process group is the guest's
# Stopped ourselves (an outer timeout, a test's teardown), we stop the guest: timeout kills
# its group (vng, QEMU) on TERM. Before this a killed run.sh left its guest running, and
# the next guest shared the host's two CPUs with it.
trap 'kill -TERM "$vm" 2>/dev/null || true' EXIT
trap 'exit 143' TERM
trap 'exit 130' INT
if [ "$mode" = exec ]; then
  tail -n +1 --pid=$vm -f "$out/log" &
  tailer=$!
  wait $vm || true
  wait $tailer 2>/dev/null || true
else
  # the unit writes to the serial console (guest-systemd.sh): its lines between the markers
  wait $vm || true
  tr -d '\r' < "$out/console.log" | sed -n '/@@smofc-guest-begin@@/,/@@smofc-guest-rc=/p' \
    | grep -v '@@smofc-guest-' | tee "$out/log"
  rc_line=$(tr -d '\r' < "$out/console.log" | grep -o '@@smofc-guest-rc=[0-9]*@@' | tail -n 1)
  [ -n "$rc_line" ] && echo "${rc_line//[^0-9]/}" > "$out/rc"
fi
if [ ! -f "$out/rc" ]; then
  echo "scripts/vm/run.sh: the guest ended without the command's exit code after $(( $(date +%s) - t0 )) s; console:" >&2
  tail -n 40 "$out/console.log" >&2
  if [ -s "$out/guest.log" ]; then  # --systemd: the command's output as far as it came
    echo "scripts/vm/run.sh: the command's output so far ($out/guest.log):" >&2
    tail -n 80 "$out/guest.log" >&2
  fi
  exit 3
fi
rc=$(cat "$out/rc")
echo "scripts/vm/run.sh: guest ran ${mode} in $(( $(date +%s) - t0 )) s, exit $rc ($out)" >&2
exit "$rc"
