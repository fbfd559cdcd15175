#!/usr/bin/env bash
# Install smofc as two systemd services (drive emulator + controller) on SocketCAN. Root.
#
#   scripts/install-service.sh [venv|system|all] [--channel vcan0]
#
#   venv    /opt/smofc/.venv with this checkout installed (needs the package registries;
#           run again after a change: the project itself is always reinstalled)
#   system  user and group smofc; /usr/local/bin/smofc; /etc/smofc/{drive,default}.yaml
#           (the shipped configs with their can: section swapped for SocketCAN on
#           --channel; an existing file is kept); vcan0 by systemd-networkd
#           (configs/networkd, only for a vcan channel); the units in /etc/systemd/system,
#           enabled. Start them with: systemctl start smofc-drive smofc
#   all     both (the default)
#
# The systemd test (tests/test_systemd_guest.py) runs exactly this: `venv` on the host,
# `system` inside the guest booted with systemd as PID 1.
set -euo pipefail
SRC="$(cd "$(dirname "$0")/.." && pwd)"
step=${1:-all}
[ $# -gt 0 ] && shift
channel=vcan0
while [ $# -gt 0 ]; do
  case "$1" in
    --channel) channel=$2; shift 2 ;;
    *) echo "install-service.sh: unknown option $1 (allowed: --channel NAME)" >&2; exit 2 ;;
  esac
done
case "$step" in venv|system|all) ;; *) echo "install-service.sh: step $step (allowed: venv, system, all)" >&2; exit 2 ;; esac
[ "$(id -u)" -eq 0 ] || { echo "install-service.sh: run as root" >&2; exit 1; }
PREFIX=/opt/smofc
VENV=$PREFIX/.venv
# The venv's interpreter must be one the service user can reach under the units'
# ProtectHome=yes: the system's, not one under /root or /home (pyenv, conda). The first
# real run under systemd failed exactly so: 203/EXEC, Permission denied.
PY=${SMOFC_PYTHON:-/usr/bin/python3}

if [ "$step" != system ]; then
  real=$(readlink -f "$PY" 2>/dev/null || true)
  case "$real" in
    ""|/root/*|/home/*) echo "install-service.sh: the interpreter ${real:-$PY} is not one user smofc can run under ProtectHome=yes (set SMOFC_PYTHON to a system python3 >= 3.11)" >&2; exit 2 ;;
  esac
  if ! "$PY" -c "import ensurepip, venv" 2>/dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
  fi
  # a venv made from another interpreter (an older recipe) is made again
  if [ -f "$VENV/pyvenv.cfg" ] && ! grep -qx "executable = $real" "$VENV/pyvenv.cfg"; then
    rm -rf "$VENV"
  fi
  # and one an interrupted run left without pip (ensurepip stopped half-way)
  if [ -d "$VENV" ] && ! [ -x "$VENV/bin/pip" ]; then
    rm -rf "$VENV"
  fi
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check "$SRC"
  # the project itself from this checkout, even when its version did not change
  "$VENV/bin/pip" install -q --disable-pip-version-check --no-deps --force-reinstall "$SRC"
fi
[ "$step" = venv ] && exit 0

[ -x "$VENV/bin/smofc" ] || { echo "install-service.sh: $VENV has no smofc: run the venv step first" >&2; exit 1; }
getent group smofc >/dev/null || groupadd --system smofc
id -u smofc >/dev/null 2>&1 || useradd --system --gid smofc --no-create-home --home-dir /nonexistent \
  --shell /usr/sbin/nologin smofc
ln -sfn "$VENV/bin/smofc" /usr/local/bin/smofc

mkdir -p /etc/smofc
for f in drive.yaml default.yaml; do
  [ -f "/etc/smofc/$f" ] && continue
  # the shipped file with its top-level can: entry replaced; comments and the rest kept
  python3 - "$SRC/configs/$f" "/etc/smofc/$f" "$channel" <<'PY'
import re, sys
src, dst, channel = sys.argv[1:]
text = open(src).read()
can = f"can: {{interface: socketcan, channel: {channel}, receive_own_messages: false}}\n"
new, n = re.subn(r"^can:.*\n(?:[ \t]+.*\n)*", can, text, count=1, flags=re.M)
if n != 1:
    sys.exit(f"install-service.sh: no top-level can: entry in {src}")
open(dst, "w").write(new)
PY
done
chmod 0644 /etc/smofc/*.yaml

if [[ "$channel" == vcan* ]]; then
  mkdir -p /etc/systemd/network
  sed "s/vcan0/$channel/" "$SRC/configs/networkd/vcan0.netdev" > "/etc/systemd/network/$channel.netdev"
  sed "s/vcan0/$channel/" "$SRC/configs/networkd/vcan0.network" > "/etc/systemd/network/$channel.network"
  systemctl enable systemd-networkd >/dev/null 2>&1 || true
  systemctl restart systemd-networkd
fi
for u in smofc-drive.service smofc.service; do
  sed "s/vcan0/$channel/g" "$SRC/configs/systemd/$u" > "/etc/systemd/system/$u"
done
systemctl daemon-reload
systemctl enable smofc-drive.service smofc.service
echo "installed: systemctl start smofc-drive smofc; journalctl -u smofc -f" >&2
