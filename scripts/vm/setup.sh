#!/usr/bin/env bash
# Set up the SocketCAN guest (idempotent; sourced by run.sh, or run on its own):
#   Debian's qemu-system-x86 (emulation: this host's /dev/kvm does not boot a stock kernel),
#   kmod and busybox-static (virtme-ng's guest tools), can-utils (candump in the tests);
#   virtme-ng in a venv of its own (.vm/vng); the kernel of Debian's linux-image-amd64,
#   downloaded with apt-get and unpacked under .vm/kernel (it ships vcan.ko).
# Exports VNG (the vng command) and KERNEL (the vmlinuz to boot).
set -euo pipefail
VM_HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VM_ROOT="$(cd "$VM_HERE/../.." && pwd)"
VM_DIR="$VM_ROOT/.vm"
mkdir -p "$VM_DIR"
# shellcheck source=../_env.sh
# udev: the guest boots this file system with systemd as PID 1, and device units (the
# units' After=sys-subsystem-net-devices-vcan0.device) come from udev
SMOFC_APT="qemu-system-x86 kmod busybox-static can-utils udev" source "$VM_ROOT/scripts/_env.sh"

if [ ! -x "$VM_DIR/vng/bin/vng" ] || [ "$VM_HERE/requirements.txt" -nt "$VM_DIR/vng/.installed" ]; then
  python3 -m venv "$VM_DIR/vng"
  "$VM_DIR/vng/bin/pip" install -q --disable-pip-version-check -r "$VM_HERE/requirements.txt"
  touch "$VM_DIR/vng/.installed"
fi
VNG="$VM_DIR/vng/bin/vng"
export PATH="$VM_DIR/vng/bin:$PATH"  # vng runs virtme-run from PATH

if ! ls "$VM_DIR"/kernel/boot/vmlinuz-* >/dev/null 2>&1; then
  pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-/ {print $2; exit}')
  if [ -z "$pkg" ]; then
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
    pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/ {print $2; exit}')
  fi
  tmp=$(mktemp -d "$VM_DIR/dl.XXXXXX")
  (cd "$tmp" && apt-get download -q "$pkg" >/dev/null 2>&1 && dpkg-deb -x ./*.deb "$tmp/x")
  rm -rf "$VM_DIR/kernel" && mv "$tmp/x" "$VM_DIR/kernel" && rm -rf "$tmp"
  echo "guest kernel: $pkg" >&2
fi
KERNEL=$(ls "$VM_DIR"/kernel/boot/vmlinuz-* | head -n 1)
# run.sh --systemd: the unit that runs its command in the guest (see the unit's comment)
unit=/etc/systemd/system/smofc-vm-run.service
if ! cmp -s "$VM_HERE/smofc-vm-run.service" "$unit"; then
  install -m 0644 "$VM_HERE/smofc-vm-run.service" "$unit"
  mkdir -p /etc/systemd/system/multi-user.target.wants
  ln -sfn "$unit" /etc/systemd/system/multi-user.target.wants/smofc-vm-run.service
fi
export VNG KERNEL
# virtme-ng's --systemd init mounts a tmpfs over /lib/modules of the host's root, which the
# guest sees read-only: without the directory there the guest's init fails and the kernel
# panics (a fresh machine without a kernel package installed has none)
[ -d /lib/modules ] || mkdir -p /lib/modules

# What Python reads on every start, for guest-cache.sh, one "DIR [SUBDIR...]" a line:
# the project's packages (its root, but only these below it: scripts/ runs the guest and
# .vm/ holds its run directory), its venv and its interpreter's prefix, the install
# recipe's venv and the system Python's library.
VM_PACKAGES="smofc smofc_daemon smofc_common smofc_protocol hw tests configs build"  # build: the compiled core
vm_cached_dirs() {
  local d
  echo "$VM_ROOT $VM_PACKAGES"
  for d in "$VM_ROOT/.venv" "$("$VM_ROOT/.venv/bin/python" -c 'import sys; print(sys.base_prefix)')" \
           /opt/smofc/.venv /usr/lib/python3.11; do
    [ -d "$d" ] && echo "$d"
  done
}
