#!/usr/bin/env bash
# The installed product, not the checkout: build the wheel, install it with the
# pinned constraints into a fresh venv outside the checkout, and from another
# folder run simulate, render to PNG, replay of the demo script and a
# 2-iteration evolve. The wheel is built from a copy of the checkout's files
# (those git tracks or would track), so nothing is written into the checkout
# and scripts/test.sh (CI) can run this beside the tests. On its own after the
# set-up:
#   bash scripts/check-wheel.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
trap 'exit 143' TERM   # scripts/test.sh stops it this way when the tests fail first: the EXIT trap still cleans up

step() { printf 'check-wheel: %s\n' "$*" >&2; }
fail() { printf 'check-wheel: FAILED: %s\n' "$*" >&2; exit 1; }

step "building the wheel"
# setuptools builds in the source tree (build/, *.egg-info): give it a copy. A file deleted but not yet
# committed is still listed by git; tar skips it.
mkdir "$work/src"
git -C "$ROOT" ls-files -z --cached --others --exclude-standard |
  tar -C "$ROOT" --null --ignore-failed-read -T - -cf - 2>/dev/null | tar -C "$work/src" -xf - ||
  fail "copying the checkout's files"
"$PYTHON" -m pip wheel --quiet --disable-pip-version-check --no-deps -w "$work/dist" "$work/src" > "$work/build.log" 2>&1 ||
  { tail -n 20 "$work/build.log" >&2; fail "pip wheel"; }
wheel=("$work"/dist/evorobogami-*.whl)

# One top-level package, and the data it reads at run time inside it.
"$PYTHON" - "${wheel[0]}" "$ROOT" <<'PY' || fail "wheel contents"
import subprocess, sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
# Every module, stylesheet and data file of the checkout's product folders is in the wheel.
mapped = {"sim": "evorobogami/sim", "render": "evorobogami/render", "study": "evorobogami/study",
          "tui": "evorobogami/tui", "evolution": "evorobogami/evolution", "data": "evorobogami/data",
          "evorobogami": "evorobogami"}
tracked = subprocess.run(["git", "-C", sys.argv[2], "ls-files", *mapped], capture_output=True, text=True,
                         check=True).stdout.split()
for path in tracked:
    if path.endswith((".py", ".tcss", ".toml", ".json")):
        top, _, rest = path.partition("/")
        assert f"{mapped[top]}/{rest}" in names, f"{path} is not in the wheel"
tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
assert tops == {"evorobogami"}, f"top-level entries besides evorobogami: {sorted(tops - {'evorobogami'})}"
for needed in ("evorobogami/data/environments/ground.toml", "evorobogami/data/designs/neutral.json",
               "evorobogami/data/designs/tutorial.json", "evorobogami/data/study.toml",
               "evorobogami/data/replays/demo.json", "evorobogami/data/experiments/default.toml",
               "evorobogami/data/experiments/synthetic-designs.json", "evorobogami/tui/study.tcss"):
    assert needed in names, f"{needed} is not in the wheel"
PY

step "installing it into a fresh venv with the pinned constraints"
"$PYTHON" -m venv "$work/venv"
# --no-compile: modules are compiled on first import instead of all at install time (the same packages).
"$work/venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-compile \
  -c "$ROOT/requirements/constraints.txt" "${wheel[0]}" > "$work/install.log" 2>&1 ||
  { tail -n 20 "$work/install.log" >&2; fail "pip install"; }

mkdir "$work/elsewhere"
cd "$work/elsewhere"
export PATH="$work/venv/bin:$PATH" PYOPENGL_PLATFORM=osmesa
installed="$("$work/venv/bin/python" -c 'import evorobogami, evorobogami.sim as s; print(s.__file__)')"
case "$installed" in "$work/venv/"*) ;; *) fail "evorobogami.sim imported from $installed, not from the venv";; esac
data="$("$work/venv/bin/python" -c 'from evorobogami import data_file; print(data_file())')"

step "$(evorobogami --version)"
step "simulate"
cp "$data/designs/neutral.json" neutral.json
evorobogami simulate neutral.json --env ground --duration 2 --json > simulate.json || fail "simulate"
"$work/venv/bin/python" -c 'import json; assert isinstance(json.load(open("simulate.json"))["fitness"], float)' ||
  fail "simulate printed no fitness"
step "render to PNG"
evorobogami render neutral.json --env valley --out neutral.png || fail "render"
"$work/venv/bin/python" -c 'from PIL import Image; assert Image.open("neutral.png").size[0] > 0' || fail "render wrote no PNG"
step "replay of the demo script"
printf 'simulation_duration_s = 0.5\nmin_seconds_between_simulations = 0\n' > short.toml
evorobogami replay "$data/replays/demo.json" --config short.toml --data study-data --no-preview || fail "replay"
test -s study-data/participants/demo/events.jsonl || fail "replay wrote no capture log"
step "monitor --once --json"
evorobogami monitor --data study-data --once --json > monitor.json || fail "monitor"
"$work/venv/bin/python" -c 'import json; json.load(open("monitor.json"))' || fail "monitor printed no JSON"
step "a 2-iteration evolve"
evorobogami evolve --env ground --iterations 2 --batch 4 --duration 1 --seed 1 --workers 1 --out run --no-progress ||
  fail "evolve"
test -s run/metrics.csv || fail "evolve wrote no metrics"
step "passed"
