#!/usr/bin/env bash
# Rebuilds the documentation's figures from shipped inputs, after the same set-up as scripts/run.sh.
#   bash scripts/figures.sh            every part below, in this order (hours: the seeding campaign)
#   bash scripts/figures.sh screens    only the named parts (walk, tutorial, screens, browser, seeding, power)
# Parts:
#   walk      docs/figures/walk.gif: the neutral robot's walk (evorobogami render);
#   tutorial  the Tutorial as written: its runnable blocks (scripts/doc_session.py docs/tutorial.md, what the docs'
#             test runs too) in build/figures/tutorial (made afresh): three synthetic participants replayed, their
#             export, the tutorial's campaign, `analyze` and `analyze-study`; their figures are copied to
#             docs/figures/tutorial-*.png;
#   screens   in build/figures/screens (made afresh), with a study config of 5 s simulations: the study app in tmux
#             at 80x24 (P01) and 100x30 (P03, "Leg 2" focused) after one practice simulation, and the monitor at
#             80x24 beside P01's live session and two synthetic participants replayed; each screen is taken with
#             `tmux capture-pane -e -p -N` and drawn a cell per character by scripts/screen2png.py
#             (app-80x24.png, app-100x30.png, monitor-80x24.png); and highlight-legs.png, four
#             `evorobogami render --highlight "legs[N]"` pictures side by side;
#   browser   browser-starting.png: `evorobogami serve` on 127.0.0.1, its page in Debian's Chromium (headless,
#             Playwright) while the app starts (scripts/browser_starting.py; it refuses a picture taken after the
#             app's first screen came: run the part again);
#   seeding   the seeding figures of Replication and Analysis (seeding-*.png) in build/figures/seeding: the campaign
#             data/experiments/conditions.toml (18 runs of 40 iterations of 30 children, 30 s simulations; about
#             4 hours on a 2-core machine) and its report with the participants' designs on the feature map;
#   power     the ten-repeat comparison and the skill sweep of Replication (power-*.png), from the runs committed
#             under results/seeding-power (`evorobogami analyze`, seconds; the campaigns that made them,
#             data/experiments/seeding-power.toml and skill-sweep.toml, take about 5 hours on a 2-core machine).
# The apps run on a tmux server of their own (its own socket), ended with everything it ran when the script ends.
# Each part but seeding takes a few minutes on a 2-core machine. Prints each figure it wrote.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
FIGURES="$ROOT/docs/figures"
BUILD="$ROOT/build/figures"
PARTS=("$@")
[ ${#PARTS[@]} -gt 0 ] || PARTS=(walk tutorial screens browser seeding power)
for part in "${PARTS[@]}"; do
  case "$part" in
    walk | tutorial | screens | browser | seeding | power) ;;
    *) echo "figures.sh: unknown part '$part' (walk, tutorial, screens, browser, seeding, power)" >&2; exit 2 ;;
  esac
done

# A fresh folder under build/figures holding a link to the shipped data/, as the docs' commands expect.
fresh() {
  rm -rf "${BUILD:?}/$1"
  mkdir -p "$BUILD/$1"
  ln -s "$ROOT/data" "$BUILD/$1/data"
  echo "$BUILD/$1"
}

part_walk() {
  evorobogami render data/designs/neutral.json --env ground --out "$FIGURES/walk.gif" --width 240 --height 180 --speedup 6
  echo "$FIGURES/walk.gif"
}

part_tutorial() {
  local work name
  work="$BUILD/tutorial"
  rm -rf "$work"
  mkdir -p "$work"
  # A fresh clone's layout (the tracked top-level entries and .venv, linked), where the page's blocks run as a
  # user runs them: scripts/doc_session.py makes them one bash script, as the documentation's test does.
  for name in $(git ls-files | cut -d/ -f1 | sort -u) .venv; do
    if [ -e "$ROOT/$name" ]; then ln -s "$ROOT/$name" "$work/$name"; fi
  done
  python scripts/doc_session.py docs/tutorial.md > "$work/tutorial.sh"
  (cd "$work" && bash -euo pipefail tutorial.sh)
  copy() {
    cp "$work/$1" "$FIGURES/$2"
    echo "$FIGURES/$2"
  }
  for name in curves boxes archives coverage-vs-paper lineage; do
    copy "reports/tutorial/figures/ground-$name.png" "tutorial-ground-$name.png"
  done
  copy reports/study/figures/ground-progression.png tutorial-study-ground-progression.png
  copy reports/study/figures/design-change.png tutorial-study-design-change.png
  copy reports/study/figures/human-archives.png tutorial-study-human-archives.png
  copy reports/study/figures/design-space.png tutorial-study-design-space.png
}

# ---------------------------------------------------------------- the screens, in tmux
TMUX_SOCKET="evorobogami-figures-$$"
tmux_() { tmux -L "$TMUX_SOCKET" "$@"; }
end_tmux() { tmux_ kill-server 2>/dev/null || true; }
SERVE_PID=""
end_serve() {
  if [ -n "$SERVE_PID" ]; then
    kill -TERM -- "-$SERVE_PID" 2>/dev/null || true
    wait "$SERVE_PID" 2>/dev/null || true
    SERVE_PID=""
  fi
}
trap 'end_tmux; end_serve' EXIT

# screen_has SESSION TEXT: the session's screen (plain text) shows TEXT.
# (Each screen is read whole before grep looks at it: an early-exiting grep -q would break the pipe, a failure
# under pipefail.)
screen_has() {
  local screen
  screen="$(tmux_ capture-pane -p -t "$1")"
  grep -qF -- "$2" <<< "$screen"
}

# wait_for SESSION TEXT [SECONDS]: until the screen shows TEXT; the screen and exit 1 after SECONDS (default 120).
wait_for() {
  local deadline=$((SECONDS + ${3:-120}))
  until screen_has "$1" "$2"; do
    if [ $SECONDS -ge $deadline ]; then
      echo "figures.sh: '$2' not on $1's screen after ${3:-120} s; the screen:" >&2
      tmux_ capture-pane -p -t "$1" >&2 || true
      exit 1
    fi
    sleep 0.5
  done
}

# wait_gone SESSION TEXT [SECONDS]: until the screen no longer shows TEXT.
wait_gone() {
  local deadline=$((SECONDS + ${3:-120}))
  while screen_has "$1" "$2"; do
    [ $SECONDS -lt $deadline ] || { echo "figures.sh: '$2' still on $1's screen after ${3:-120} s" >&2; exit 1; }
    sleep 0.5
  done
}

# focused SESSION TEXT: TEXT (no regular-expression characters) is drawn bold on the screen: the focused row.
focused() {
  local screen
  screen="$(tmux_ capture-pane -e -p -t "$1")"
  grep -qaP -- "\x1b\[1m(\x1b\[[0-9;]*m)*[^\x1b]*\Q$2\E" <<< "$screen"
}

# move_to SESSION KEY TEXT: press KEY until TEXT is focused, at most 40 times.
move_to() {
  local presses
  for presses in $(seq 40); do
    focused "$1" "$3" && return 0
    tmux_ send-keys -t "$1" "$2"
    sleep 0.5
  done
  echo "figures.sh: '$3' never took the focus on $1's screen" >&2
  exit 1
}

# capture SESSION NAME COLUMNS ROWS: the screen as docs/figures/NAME.png (and its capture, NAME.ans, in the work
# folder).
capture() {
  tmux_ capture-pane -e -p -N -t "$1" > "$work/$2.ans"
  python scripts/screen2png.py "$work/$2.ans" "$FIGURES/$2.png" "$3" "$4"
  echo "$FIGURES/$2.png"
}

# start_app SESSION COLUMNS ROWS COMMAND...: COMMAND in a detached tmux session of that size, in true colour.
start_app() {
  local session=$1 columns=$2 rows=$3
  shift 3
  tmux_ new-session -d -s "$session" -x "$columns" -y "$rows" -c "$work" \
    env TERM=xterm-256color COLORTERM=truecolor PATH="$PATH" PYOPENGL_PLATFORM=osmesa "$@"
}

# practice_after_one_simulation SESSION: from the consent screen to the practice, one simulation, its walk played,
# and the wait before the next simulation over.
practice_after_one_simulation() {
  wait_for "$1" "I agree"
  tmux_ send-keys -t "$1" Enter
  wait_for "$1" "Start practice"
  tmux_ send-keys -t "$1" n
  wait_for "$1" "Start the task"
  tmux_ send-keys -t "$1" s
  wait_for "$1" "w: watch the walk again" 300
  wait_gone "$1" "Simulate in " 60
  sleep 1
}

part_screens() {
  local work leg
  work="$(fresh screens)"
  cat > "$work/study.toml" <<'EOF'
# The docs' screen captures: the shipped study config with 5 s simulations.
simulation_duration_s = 5
EOF
  (cd "$work" && evorobogami replay data/replays/synthetic-01.json data/replays/synthetic-02.json \
     --config study.toml --data study-data --no-preview > replay.log)

  start_app app-80x24 80 24 evorobogami study --config study.toml --data study-data --participant P01
  practice_after_one_simulation app-80x24
  capture app-80x24 app-80x24 80 24

  start_app monitor 80 24 evorobogami monitor --data study-data
  wait_for monitor "P01"
  wait_for monitor "1 connected"
  move_to monitor Down "P01"  # the cursor on P01's row
  wait_for monitor "P01: participant"
  capture monitor monitor-80x24 80 24
  tmux_ send-keys -t monitor q
  tmux_ send-keys -t app-80x24 C-q

  start_app app-100x30 100 30 evorobogami study --config study.toml --data study-data --participant P03
  practice_after_one_simulation app-100x30
  move_to app-100x30 Tab "Leg 2 · rear left"
  sleep 2  # the preview redrawn with the leg lit
  capture app-100x30 app-100x30 100 30
  tmux_ send-keys -t app-100x30 C-q
  end_tmux

  for leg in 0 1 2 3; do
    evorobogami render data/designs/neutral.json --out "$work/leg$leg.png" --highlight "legs[$leg]" --width 320 --height 240
  done
  python - "$work" "$FIGURES/highlight-legs.png" <<'EOF'
import sys
from pathlib import Path

from PIL import Image

work, out = Path(sys.argv[1]), sys.argv[2]
legs = [Image.open(work / f"leg{n}.png").convert("RGB") for n in range(4)]
row = Image.new("RGB", (sum(leg.width for leg in legs), max(leg.height for leg in legs)))
x = 0
for leg in legs:
    row.paste(leg, (x, 0))
    x += leg.width
row.save(out)
EOF
  echo "$FIGURES/highlight-legs.png"
}

# ---------------------------------------------------------------- the browser
part_browser() {
  local work port
  work="$(fresh browser)"
  printf '# The docs browser capture: the shipped study config.\n' > "$work/study.toml"
  port="$(python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
  # In a process group of its own, so that the server and the apps it started end together.
  setsid evorobogami serve --host 127.0.0.1 --port "$port" --config "$work/study.toml" --data "$work/study-data" \
    > "$work/serve.log" 2>&1 &
  SERVE_PID=$!
  local deadline=$((SECONDS + 60))
  until python -c "import socket, sys; sys.exit(socket.socket().connect_ex(('127.0.0.1', $port)))" 2>/dev/null; do
    [ $SECONDS -lt $deadline ] || { echo "figures.sh: evorobogami serve did not listen; $work/serve.log" >&2; exit 1; }
    sleep 0.5
  done
  python scripts/browser_starting.py "http://127.0.0.1:$port/" "$FIGURES/browser-starting.png"
  end_serve
}

# ---------------------------------------------------------------- the seeding campaign
part_seeding() {
  local work env
  work="$(fresh seeding)"
  (
    cd "$work"
    evorobogami experiment data/experiments/conditions.toml --no-progress
    evorobogami analyze runs/conditions --out report --no-gifs --data data/experiments/synthetic-designs.json
  )
  for env in ground sine valley; do
    cp "$work/report/figures/$env-coverage-vs-paper.png" "$FIGURES/seeding-$env-coverage-vs-paper.png"
    echo "$FIGURES/seeding-$env-coverage-vs-paper.png"
  done
  cp "$work/report/figures/design-space.png" "$FIGURES/seeding-design-space.png"
  echo "$FIGURES/seeding-design-space.png"
}

# ---------------------------------------------------------------- the ten repeats and the skill sweep
part_power() {
  local work
  work="$(fresh power)"
  evorobogami analyze results/seeding-power --out "$work/report" --no-gifs
  cp "$work/report/figures/sine-coverage-vs-paper.png" "$FIGURES/power-sine-coverage-vs-paper.png"
  cp "$work/report/figures/sine-skill-sweep.png" "$FIGURES/power-sine-skill-sweep.png"
  echo "$FIGURES/power-sine-coverage-vs-paper.png"
  echo "$FIGURES/power-sine-skill-sweep.png"
}

for part in "${PARTS[@]}"; do
  "part_$part"
done
