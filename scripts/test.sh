#!/usr/bin/env bash
# The whole test suite (and ruff), after the same set-up as the main job.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
ruff check .
exec python -m pytest -q "$@"
