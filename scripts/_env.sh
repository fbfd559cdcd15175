# Sourced by scripts/*.sh: create or reuse .venv and install the project into it.
# Debian packages named in SMOFC_APT (space-separated) are installed when missing.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3}"

apt_install() {
  local missing=()
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ]; then
    echo "needs Debian packages: ${missing[*]} (run as root, or install them)" >&2
    return 1
  fi
  echo "installing Debian packages: ${missing[*]}" >&2
  DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
}

if [ -n "${SMOFC_APT:-}" ]; then
  # shellcheck disable=SC2086
  apt_install $SMOFC_APT
fi

if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.smofc-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -e ".[${SMOFC_EXTRAS:-test}]"
  touch "$stamp"
fi
# The control core and the plant compiled from their one source (mypyc, which comes with
# the test extra's mypy; a C compiler): a no-op while the build is fresh, and a build
# older than its source never runs (smofc_common/compiled.py). Without it the
# interpreted core runs, the same results slower.
command -v cc >/dev/null || apt_install gcc || true
.venv/bin/python scripts/build_core.py >&2 || echo "the compiled core did not build: the interpreted one runs" >&2
export PATH="$ROOT/.venv/bin:$PATH"
