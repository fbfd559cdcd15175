#!/usr/bin/env bash
# Set up (.venv, the project with its test extras, Debian packages) and run every test:
# the suite here, then the SocketCAN tests (-m vcan) on vcan0: natively where this
# kernel has it, else inside an emulated guest with Debian's stock kernel
# (scripts/vm/run.sh, set up from the package registries on first use); then the
# systemd tests (-m systemd): the install recipe's venv step here, the rest under
# systemd as PID 1 in the guest (scripts/vm/run.sh --systemd).
# Extra arguments go to the native pytest run, e.g. scripts/test.sh -k localbus
# (with arguments, the guest part is left out: SMOFC_GUEST_TESTS=1 keeps it).
set -euo pipefail
SMOFC_EXTRAS=test
# chromium + node: the browser check of the Rerun web viewer (tests/test_telemetry.py)
SMOFC_APT="${SMOFC_APT:-chromium nodejs}"
source "$(dirname "$0")/_env.sh"
if [ ! -d tests/browser/node_modules/playwright-core ]; then
  command -v npm >/dev/null || apt_install npm
  (cd tests/browser && npm ci --no-audit --no-fund --silent)
fi
has_vcan() { .venv/bin/python -c "from tests.conftest import vcan0_up; raise SystemExit(not vcan0_up())" 2>/dev/null; }
guest="${SMOFC_GUEST_TESTS:-$([ $# -eq 0 ] && echo 1 || echo 0)}"
rc=0
t0=0  # SECONDS counts from the start: the set-up above
took() { echo "== $1: $((SECONDS - t0)) s ==" >&2; t0=$SECONDS; }
took "set-up"
if has_vcan; then
  # Tests start their own processes on a private bus directory each; none needs a service.
  .venv/bin/python -m pytest -q -p no:cacheprovider -m "not systemd" "$@" || rc=$?
  took "the tests here, the SocketCAN tests on this kernel's vcan0"
else
  .venv/bin/python -m pytest -q -p no:cacheprovider -m "not vcan and not systemd" "$@" || rc=$?
  took "the tests here"
  if [ "$guest" = 1 ]; then
    echo "== the SocketCAN tests (-m vcan) in the guest (scripts/vm/run.sh) =="
    bash scripts/vm/run.sh .venv/bin/python -m pytest -q -p no:cacheprovider -m vcan || rc=$?
    took "the SocketCAN tests in the guest"
  fi
fi
if [ "$guest" = 1 ]; then
  echo "== the systemd tests (-m systemd) under systemd as PID 1 in the guest (scripts/vm/run.sh --systemd) =="
  bash scripts/install-service.sh venv || rc=$?
  bash scripts/vm/run.sh --systemd .venv/bin/python -m pytest -q -p no:cacheprovider -m systemd \
    tests/test_systemd_guest.py || rc=$?
  took "the systemd tests in the guest"
fi
exit $rc
