#!/usr/bin/env bash
# Sourced by scripts/run.sh, scripts/docs.sh and scripts/test.sh: checks the
# system (Python >= 3.11 with venv, the OSMesa library), then makes .venv with
# the pinned dependencies. Idempotent and quick when nothing changed (a stamp
# file records what was installed). With EVOROBOGAMI_BOOTSTRAP=steps it only
# defines the two steps, bootstrap_system and bootstrap_venv, for the caller to
# run (scripts/test.sh starts the wheel check between them).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PYTHON="${PYTHON:-python3}"

bootstrap_system() {
  need_apt=()
  if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "EvoRobogami needs Python >= 3.11 (found: $("$PYTHON" --version 2>&1)). Set PYTHON=/path/to/python3.11." >&2
    return 1
  fi
  if ! "$PYTHON" -c 'import ensurepip, venv' 2>/dev/null; then
    need_apt+=("python3-venv")
  fi
  # ctypes asks /sbin/ldconfig by its full path, which a non-root PATH may lack.
  if ! "$PYTHON" -c 'import ctypes.util, sys; sys.exit(ctypes.util.find_library("OSMesa") is None)'; then
    need_apt+=("libosmesa6")
  fi
  if [ ${#need_apt[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
      echo "Installing system packages: ${need_apt[*]}" >&2
      DEBIAN_FRONTEND=noninteractive apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
    else
      echo "Missing system packages. Run: sudo apt-get install -y ${need_apt[*]}" >&2
      return 1
    fi
  fi
}

bootstrap_venv() {
  # --no-compile: the same packages, without byte-compiling every module of them at install time (Python compiles
  # and caches each module on its first import; most are never imported).
  stamp="$VENV/.evorobogami-installed"
  wanted="$(cat "$ROOT/requirements/constraints.txt" "$ROOT/pyproject.toml" | sha256sum | cut -d' ' -f1)"
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$wanted" ]; then
    [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
    echo "Installing the pinned dependencies into $VENV (log: $VENV/install.log)" >&2
    if ! { "$VENV/bin/python" -m pip install --disable-pip-version-check --upgrade pip &&
           "$VENV/bin/python" -m pip install --disable-pip-version-check --no-compile \
             -c "$ROOT/requirements/constraints.txt" -e "$ROOT[dev]"; } > "$VENV/install.log" 2>&1; then
      tail -n 20 "$VENV/install.log" >&2
      echo "Installing the dependencies failed; the whole log is $VENV/install.log" >&2
      return 1
    fi
    echo "$wanted" > "$stamp"
  fi
  export PYOPENGL_PLATFORM=osmesa
  export PATH="$VENV/bin:$PATH"
}

if [ "${EVOROBOGAMI_BOOTSTRAP:-}" != "steps" ]; then
  bootstrap_system
  bootstrap_venv
fi
