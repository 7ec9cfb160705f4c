#!/usr/bin/env bash
# Builds the documentation site (mkdocs, Material theme) from docs/ into site/, after the same set-up as
# scripts/run.sh. Arguments go to `mkdocs build` (scripts/test.sh passes --strict: a broken link, a missing
# page or a generated reference that cannot be made fails). Works offline: no fonts or plugins are fetched.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
export NO_MKDOCS_2_WARNING=1  # the theme's notice about its successor, printed on every build
# Not --quiet: it hides the warnings from the counter that --strict fails on (a broken anchor built "cleanly").
# The INFO lines (one per page and plugin step) are left out here instead; warnings and errors still show.
mkdocs build --site-dir "$ROOT/site" "$@" 2>&1 | { grep -v '^INFO ' || true; }
