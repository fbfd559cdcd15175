#!/usr/bin/env bash
# Set up (.venv, the project with its test extras, Debian packages) and run every test
# (each part prints its slowest tests: where CI's time goes): the suite here, with the
# SocketCAN tests (-m vcan) on vcan0 where this kernel has it;
# then, in an emulated guest with Debian's stock kernel and systemd as PID 1
# (scripts/vm/run.sh --systemd, set up from the package registries on first use), the
# systemd tests (-m systemd; the install recipe's venv step runs here) and, where this
# kernel has no vcan, the SocketCAN tests.
# Extra arguments go to the native pytest run, e.g. scripts/test.sh -k localbus
# (with arguments, the guest part is left out: SMOFC_GUEST_TESTS=1 keeps it);
# scripts/test.sh -m quick is the development loop (the lockstep tests but the slow ones).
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
  marks="systemd" modules=""
else
  if [ $# -eq 0 ]; then
    # the computation-only tests on every CPU, then the real-time ones one at a time: a
    # test's processes must not share the CPUs with another test's
    .venv/bin/python -m pytest -q -p no:cacheprovider -n "$(nproc)" -m "lockstep and not vcan and not systemd" --durations=10 || rc=$?
    took "the lockstep tests here, on $(nproc) CPUs"
    .venv/bin/python -m pytest -q -p no:cacheprovider -m "not lockstep and not vcan and not systemd" --durations=20 || rc=$?
  elif [ "$*" = "-m quick" ]; then
    # the development loop: the lockstep tests but the slow ones, on every CPU
    .venv/bin/python -m pytest -q -p no:cacheprovider -n "$(nproc)" -m quick || rc=$?
  else
    .venv/bin/python -m pytest -q -p no:cacheprovider -m "not vcan and not systemd" "$@" || rc=$?
  fi
  took "the tests here"
  # only the modules that have them: the guest imports ~40x slower than here
  marks="vcan or systemd" modules=$(grep -l "mark\.vcan" tests/test_*.py || true)
fi
if [ "$guest" = 1 ]; then
  # One guest for both (a boot is a minute or more of emulation). The systemd modules
  # first: they run the README's install recipe, whose networkd files make vcan0 there,
  # as on a rig; the SocketCAN tests then use it (the units stopped).
  echo "== the tests marked '$marks' in the guest, systemd as PID 1 (scripts/vm/run.sh --systemd) =="
  bash scripts/install-service.sh venv || rc=$?
  # shellcheck disable=SC2046,SC2086 # one word per module
  bash scripts/vm/run.sh --systemd .venv/bin/python -m pytest -q -p no:cacheprovider --durations=20 -m "$marks" \
    $(grep -l "mark\.systemd" tests/test_*.py) $modules || rc=$?
  took "the tests in the guest"
fi
exit $rc
