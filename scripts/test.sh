#!/usr/bin/env bash
# The whole test suite (and ruff), after the same set-up as the main job; with no
# arguments (as CI runs it) it also checks the installed wheel from outside the
# checkout (scripts/check-wheel.sh). Arguments go to pytest and skip the wheel check.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
ruff check .
python -m pytest -q "$@"
if [ $# -eq 0 ]; then
  bash scripts/check-wheel.sh
fi
