#!/usr/bin/env bash
# systemd as PID 1 in the guest (run.sh --systemd).
#   guest-systemd.sh --cmdline OUT   prints the kernel command line that runs this script
#                                    as systemd's own transient unit (systemd-run-generator)
#   guest-systemd.sh OUT             (inside the guest, from that unit) vcan0 up, then the
#                                    command of run.sh; its output and exit code go to
#                                    the serial console between markers run.sh reads
# virtme-ng mounts --rwdir only from its console's init, which systemd.run does not
# wait for: the serial console is the one channel out that exists from boot.
set -u
HERE="$(cd "$(dirname "$0")" && pwd)"
if [ "${1:-}" = "--cmdline" ]; then
  out=$2
  # the host's own services come along with its file system: keep them out of the guest
  masks="postgresql.service systemd-logind.service getty@tty1.service serial-getty@ttyS0.service e2scrub_reap.service
    systemd-timesyncd.service apt-daily.timer apt-daily-upgrade.timer man-db.timer dpkg-db-backup.timer e2scrub_all.timer
    fstrim.timer"
  printf 'systemd.run="/bin/bash %s %s" systemd.run_success_action=poweroff systemd.run_failure_action=poweroff' \
    "$HERE/guest-systemd.sh" "$out"
  for m in $masks; do printf ' systemd.mask=%s' "$m"; done
  printf ' systemd.show_status=0\n'
  exit 0
fi
out=$1
cmd=$(cat "$out/cmd")
exec > /dev/ttyS0 2>&1
echo "@@smofc-guest-begin@@"
# The root is this host's file system, read-only: what an install writes goes to tmpfs
# overlays, as virtme-ng's own init does in --exec mode. vcan0 is left to networkd.
for d in /etc /var /tmp /usr/local /root; do
  w=/run/smofc-overlay$d
  mkdir -p "$w/upper" "$w/work"
  mount -t overlay overlay -o "lowerdir=$d,upperdir=$w/upper,workdir=$w/work" "$d"
done
export SMOFC_GUEST=1 SMOFC_GUEST_SYSTEMD=1 PYTHONDONTWRITEBYTECODE=1 SMOFC_VM_OUT=/run/smofc-vm-out
mkdir -p "$SMOFC_VM_OUT"
cd "$(cd "$HERE/../.." && pwd)"
rc=0
bash -c "$cmd" || rc=$?
echo "@@smofc-guest-rc=$rc@@"
