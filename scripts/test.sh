#!/usr/bin/env bash
# Set up (.venv, the project with its test extras, Debian packages) and run every test.
# Extra arguments go to pytest, e.g. scripts/test.sh -k localbus
set -euo pipefail
SMOFC_EXTRAS=test
# chromium + node: the browser check of the Rerun web viewer (tests/test_telemetry.py)
SMOFC_APT="${SMOFC_APT:-chromium nodejs}"
source "$(dirname "$0")/_env.sh"
if [ ! -d tests/browser/node_modules/playwright-core ]; then
  command -v npm >/dev/null || apt_install npm
  (cd tests/browser && npm ci --no-audit --no-fund --silent)
fi
# Tests start their own processes on a private bus directory each; none needs a service.
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
