#!/usr/bin/env bash
# systemd as PID 1 in the guest (run.sh --systemd).
#   guest-systemd.sh --cmdline OUT   prints the kernel command line that makes
#                                    smofc-vm-run.service run this script in the guest
#   guest-systemd.sh OUT             (inside the guest, from that unit) the command of
#                                    run.sh; its output and exit code go to the serial
#                                    console between markers run.sh reads; then poweroff
# virtme-ng mounts --rwdir only from its console's init, which a unit does not wait
# for: the serial console is the one channel out that exists from boot.
set -u
HERE="$(cd "$(dirname "$0")" && pwd)"
if [ "${1:-}" = "--cmdline" ]; then
  # smofc-vm-run.service (installed by setup.sh) runs this script with OUT in the guest
  printf 'smofc.vm_script=%s smofc.vm_out=%s systemd.show_status=0\n' "$HERE/guest-systemd.sh" "$2"
  exit 0
fi
out=$1
cmd=$(cat "$out/cmd")
# into a file first: a getty that starts on the serial line hangs up every descriptor
# opened on it before; the file goes to a fresh one at the end
log=/run/smofc-vm.log
exec > "$log" 2>&1
# The root is this host's file system, read-only: what an install writes goes to tmpfs
# overlays, as virtme-ng's own init does in --exec mode. vcan0 is left to networkd.
for d in /etc /var /tmp /usr/local /root; do
  w=/run/smofc-overlay$d
  mkdir -p "$w/upper" "$w/work"
  mount -t overlay overlay -o "lowerdir=$d,upperdir=$w/upper,workdir=$w/work" "$d"
done
bash "$HERE/guest-cache.sh" "$out"
bash "$HERE/guest-rt.sh"
# The run's directory (run.sh's --rwdir, virtme-ng's first init mount): mounted here
# for the logs the tests keep there (SMOFC_VM_OUT), since the console's init that would
# mount it runs late or not at all. The command's output and exit code still take the
# serial console, which works whatever this mount does.
keep=/run/smofc-vm-out
fstype=$(tr ' ' '\n' < /proc/cmdline | sed -n 's/^virtme_initmount0_fstype=//p')
if mountpoint -q "$out"; then
  keep=$out
elif [ "$fstype" = 9p ] && mount -t 9p -o trans=virtio,version=9p2000.L,access=any,msize=524288 virtme.initmount0 "$out"; then
  keep=$out
elif [ "$fstype" = virtiofs ] && mount -t virtiofs virtme.initmount0 "$out"; then
  keep=$out
else
  echo "guest-systemd: the run's directory is not mounted ($fstype): the tests' logs stay in the guest" >&2
fi
export SMOFC_GUEST=1 SMOFC_GUEST_SYSTEMD=1 PYTHONDONTWRITEBYTECODE=1 SMOFC_VM_OUT=$keep
mkdir -p "$SMOFC_VM_OUT"
cd "$(cd "$HERE/../.." && pwd)"
# the command's output also into the run's directory as it comes (guest.log): a guest
# stopped by run.sh's time limit never reaches the console's dump below, and that file
# then says which test it was in
rc_file=/run/smofc-vm.rc
{ rc=0; bash -c "$cmd" || rc=$?; echo "$rc" > "$rc_file"; } 2>&1 | tee -a "$SMOFC_VM_OUT/guest.log"
rc=$(cat "$rc_file" 2>/dev/null || echo 1)
if [ "$rc" != 0 ]; then
  echo "== journal of the smofc units =="
  journalctl --no-pager -o short-monotonic -u smofc-drive.service -u smofc.service | tail -n 80
fi
{ echo "@@smofc-guest-begin@@"; cat "$log"; echo "@@smofc-guest-rc=$rc@@"; } > /dev/ttyS0 2>&1
systemctl --no-block poweroff
