#!/usr/bin/env bash
# The whole test suite (ruff, the documentation site built with --strict, then pytest), after the same set-up
# as the main job; with no arguments (as CI runs it) it also checks the installed wheel from outside the checkout
# (scripts/check-wheel.sh), beside the rest.
set -euo pipefail
EVOROBOGAMI_BOOTSTRAP=steps source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
bootstrap_system

# With no arguments (as CI runs it): the installed wheel, from outside the checkout (scripts/check-wheel.sh),
# beside the rest. It needs only the system Python and OSMesa (checked just above), and writes nothing into the
# checkout: it makes its own venv while .venv is made, then runs the installed CLI while the tests run (they
# leave a core idle about a sixth of the time: waits on subprocesses, sshd, the browser). Its output is printed
# once the tests end.
wheel_pid=""
if [ $# -eq 0 ]; then
  wheel_log="$(mktemp)"
  set -m   # job control for this one job: it gets its own process group, so that it can be ended as a whole
  bash scripts/check-wheel.sh > "$wheel_log" 2>&1 &
  wheel_pid=$!
  set +m
  # A failure first (set -e), ctrl+c or a TERM end the check and everything it started.
  trap 'kill -TERM -- "-$wheel_pid" 2>/dev/null || true; wait "$wheel_pid" 2>/dev/null || true; rm -f "$wheel_log"' EXIT
  trap 'exit 130' INT
  trap 'exit 143' TERM
  echo "check-wheel: started beside the set-up and the tests; its output follows them" >&2
fi
bootstrap_venv

# System packages only the tests use: openssh-server (tests/e2e/test_ssh.py runs a real sshd on loopback), tmux
# (the pty that test reads the screen from), acl (scripts/setup-ssh-study.sh grants read access with it) and
# Debian's chromium (tests/e2e/test_browser.py; Playwright drives it by path, no browser is ever downloaded),
# caddy and openssl (tests/tui/test_tui_serve_proxy.py runs the TLS reverse-proxy recipe on loopback).
# Installed when root with apt-get; otherwise those tests are skipped and say which package is missing.
test_apt=()
[ -x /usr/sbin/sshd ] || test_apt+=("openssh-server")
command -v tmux >/dev/null || test_apt+=("tmux")
command -v setfacl >/dev/null || test_apt+=("acl")
[ -x /usr/bin/chromium ] || test_apt+=("chromium")
command -v caddy >/dev/null || test_apt+=("caddy")
command -v openssl >/dev/null || test_apt+=("openssl")
if [ ${#test_apt[@]} -gt 0 ] && [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "Installing the tests' system packages: ${test_apt[*]}" >&2
  # No service may start from the install (openssh-server would start an sshd on port 22).
  no_services=0
  if [ ! -e /usr/sbin/policy-rc.d ]; then
    printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod 755 /usr/sbin/policy-rc.d && no_services=1
  fi
  { DEBIAN_FRONTEND=noninteractive apt-get update -qq &&
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${test_apt[@]}"; } >/dev/null ||
    echo "Could not install ${test_apt[*]}: the tests that need them will be skipped" >&2
  [ "$no_services" -eq 0 ] || rm -f /usr/sbin/policy-rc.d
fi

ruff check .
bash scripts/docs.sh --strict   # a broken link, a missing page or an unmakeable reference fails here
# Two workers on 2 cores (pytest-xdist); --dist loadgroup keeps each xdist_group (the sshd tests, the browser
# tests) on one worker, one test after another. `bash scripts/test.sh -m "not slow"` is the quick loop.
python -m pytest -q -n auto --dist loadgroup --durations=15 "$@"   # the 15 slowest tests listed at the end
if [ -n "$wheel_pid" ]; then
  wheel_status=0
  wait "$wheel_pid" || wheel_status=$?
  cat "$wheel_log" >&2
  trap - EXIT
  rm -f "$wheel_log"
  exit "$wheel_status"
fi
