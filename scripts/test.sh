#!/usr/bin/env bash
# Set up (.venv, the project with its test extras, Debian packages) and run every test.
# Extra arguments go to pytest, e.g. scripts/test.sh -k localbus
set -euo pipefail
SMOFC_EXTRAS=test
source "$(dirname "$0")/_env.sh"
# Tests start their own processes on a private bus directory each; none needs a service.
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
