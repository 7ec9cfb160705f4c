#!/usr/bin/env bash
# Builds the documentation site (mkdocs, Material theme) from docs/ into site/, after the same set-up as
# scripts/run.sh. Arguments go to `mkdocs build` (scripts/test.sh passes --strict: a broken link, a missing
# page or a generated reference that cannot be made fails). Works offline: no fonts or plugins are fetched.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
export NO_MKDOCS_2_WARNING=1  # the theme's notice about its successor, printed on every build
exec mkdocs build --quiet --site-dir "$ROOT/site" "$@"
