#!/usr/bin/env bash
# Set up (.venv, the project with its test extras, Debian packages) and run every test
# (each part prints its slowest tests: where CI's time goes). With no arguments: an
# emulated guest with Debian's stock kernel and systemd as PID 1 (scripts/vm/run.sh
# --systemd, set up from the package registries on first use) runs the systemd tests
# (the install recipe's venv step runs here) and, where this kernel has no vcan, the
# SocketCAN tests, in the background; beside it, at nice 19, the computation-only tests
# here; then the real-time tests here one at a time (with the SocketCAN ones where this
# kernel has vcan0).
# Extra arguments go to one native pytest run, e.g. scripts/test.sh -k localbus (the guest
# part is then left out; SMOFC_GUEST_TESTS=1 runs it after);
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
has_vcan() { .venv/bin/python -c "from tests.support.common import vcan0_up; raise SystemExit(not vcan0_up())" 2>/dev/null; }
guest="${SMOFC_GUEST_TESTS:-$([ $# -eq 0 ] && echo 1 || echo 0)}"
rc=0
t0=0  # SECONDS counts from the start: the set-up above
took() { echo "== $1: $((SECONDS - t0)) s ==" >&2; t0=$SECONDS; }
took "set-up"
# what runs natively: the SocketCAN tests too where this kernel has vcan0; the guest gets
# the systemd modules and, where there is no vcan here, the modules with SocketCAN tests
# (only those: the guest imports ~40x slower than here)
if has_vcan; then
  here="not systemd" marks="systemd" modules=""
else
  here="not vcan and not systemd" marks="vcan or systemd" modules=$(grep -l "mark\.vcan" tests/test_*.py || true)
fi
guest_part() {
  # One guest for both (a boot is a minute or more of emulation). The systemd modules
  # first: they run the install recipe (docs/guide/daemon.md), whose networkd files make vcan0 there,
  # as on a rig; the SocketCAN tests then use it (the units stopped).
  echo "== the tests marked '$marks' in the guest, systemd as PID 1 (scripts/vm/run.sh --systemd) =="
  local grc=0
  bash scripts/install-service.sh venv || grc=$?
  # shellcheck disable=SC2046,SC2086 # one word per module
  # -v: each test named as it starts (guest.log, live in the run's directory, then says
  # which one a stuck guest was in); a test past 600 s dumps every thread's stack
  bash scripts/vm/run.sh --systemd .venv/bin/python -m pytest -v -p no:cacheprovider --durations=20 \
    -o faulthandler_timeout=600 -m "$marks" \
    $(grep -l "mark\.systemd" tests/test_*.py) $modules || grc=$?
  return $grc
}
if [ $# -eq 0 ]; then
  if [ "$guest" = 1 ]; then
    # The guest first, in the background: its emulation is most of CI's time. Beside it,
    # at nice 19 (the guest's CPUs come first), the computation-only tests: the lockstep
    # ones and the studies (marked dask), one at a time; nothing real-time shares the
    # CPUs with the guest. Then the real-time tests here, one at a time, alone.
    glog=$(mktemp --tmpdir smofc-guest.XXXXXX)
    guest_part > "$glog" 2>&1 &
    gpid=$! gstart=$SECONDS
    nice -n 19 .venv/bin/python -m pytest -q -p no:cacheprovider -m "(lockstep or dask) and $here" \
      --durations=10 || rc=$?
    took "the computation-only tests here, at nice 19 beside the guest"
    grc=0
    wait "$gpid" || grc=$?
    cat "$glog"
    rm -f "$glog"
    [ "$grc" = 0 ] || rc=$grc
    echo "== the tests in the guest: $((SECONDS - gstart)) s from its start ==" >&2
    t0=$SECONDS
  else
    # the computation-only tests on every CPU, then the real-time ones one at a time: a
    # test's processes must not share the CPUs with another test's
    .venv/bin/python -m pytest -q -p no:cacheprovider -n "$(nproc)" -m "lockstep and $here" --durations=10 || rc=$?
    took "the lockstep tests here, on $(nproc) CPUs"
  fi
  sel="not lockstep and $here"
  [ "$guest" = 1 ] && sel="not lockstep and not dask and $here"
  .venv/bin/python -m pytest -q -p no:cacheprovider -m "$sel" --durations=20 || rc=$?
  took "the real-time tests here, one at a time"
else
  if [ "$*" = "-m quick" ]; then
    # the development loop: the lockstep tests but the slow ones, on every CPU
    .venv/bin/python -m pytest -q -p no:cacheprovider -n "$(nproc)" -m quick || rc=$?
  else
    .venv/bin/python -m pytest -q -p no:cacheprovider -m "$here" "$@" || rc=$?
  fi
  took "the tests here"
  if [ "$guest" = 1 ]; then
    guest_part || rc=$?
    took "the tests in the guest"
  fi
fi
exit $rc
