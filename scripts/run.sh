#!/usr/bin/env bash
# The main job: set everything up, then run EvoRobogami on its embedded defaults.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
if [ "$#" -gt 0 ]; then
  exec evorobogami "$@"
fi
exec evorobogami study
