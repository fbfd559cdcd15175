#!/usr/bin/env bash
# Bring up vcan0 for the SocketCAN variant (root). Kernels without vcan (as on our
# CI VM) fail here with a clear message; use the localbus configs there.
set -euo pipefail
dev=${1:-vcan0}
if ! modprobe vcan 2>/dev/null && ! ip link add dev "$dev" type vcan 2>/dev/null; then
  if ! ip link show "$dev" >/dev/null 2>&1; then
    echo "setup-vcan: this kernel has no vcan support (no module, 'ip link add type vcan' refused)" >&2
    exit 1
  fi
fi
ip link show "$dev" >/dev/null 2>&1 || ip link add dev "$dev" type vcan
ip link set up "$dev"
ip -details link show "$dev"
