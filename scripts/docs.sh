#!/usr/bin/env bash
# Build the documentation site into site/ (mkdocs, --strict: a broken link or a page
# left out of the nav fails), after regenerating its references from the code
# (scripts/gen_docs.py). `scripts/docs.sh serve` serves it on 127.0.0.1:8000 instead.
set -euo pipefail
export NO_MKDOCS_2_WARNING=1  # mkdocs-material's banner about its successor
SMOFC_EXTRAS=test
source "$(dirname "$0")/_env.sh"
python scripts/gen_docs.py
if [ "${1:-}" = serve ]; then
  exec mkdocs serve --strict -a 127.0.0.1:8000
fi
mkdocs build --strict  # not --quiet: it hides the warnings --strict counts
echo "site/index.html"
