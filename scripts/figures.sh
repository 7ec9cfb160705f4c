#!/usr/bin/env bash
# Rebuilds the documentation's figures from shipped inputs, after the same set-up as scripts/run.sh:
#   - docs/figures/walk.gif: the neutral robot's walk (evorobogami render);
#   - the Tutorial's pipeline, exactly its commands, in build/figures (made afresh): three synthetic participants
#     replayed, their export, the tutorial's campaign (the TOML block of docs/tutorial.md), `analyze` and
#     `analyze-study`; their figures are copied to docs/figures/tutorial-*.png.
# Not made here: the screen captures (app-*.png, monitor-*.png: the app in tmux, `tmux capture-pane -e -p -N` drawn
# to PNG a cell per character) and highlight-legs.png (four `evorobogami render --highlight` pictures side by side).
# Takes about 15 minutes on a quiet 2-core machine. Prints each figure it wrote.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
FIGURES="$ROOT/docs/figures"
WORK="$ROOT/build/figures"

evorobogami render data/designs/neutral.json --env ground --out "$FIGURES/walk.gif" --width 240 --height 180 --speedup 6
echo "$FIGURES/walk.gif"

rm -rf "$WORK"
mkdir -p "$WORK"
ln -s "$ROOT/data" "$WORK/data"
# The campaign file is the Tutorial's own block, so the page and the figures cannot disagree.
awk '/^```toml$/ {inside = 1; next} /^```$/ && inside {exit} inside' docs/tutorial.md > "$WORK/tutorial.toml"
(
  cd "$WORK"
  evorobogami replay data/replays/synthetic-01.json data/replays/synthetic-02.json data/replays/synthetic-03.json --data study-data --no-preview
  evorobogami export --data study-data --out designs.json
  evorobogami experiment tutorial.toml --no-progress
  evorobogami analyze runs/tutorial --out reports/tutorial --no-gifs
  evorobogami analyze-study --data study-data --out reports/study --runs runs/tutorial
)
copy() {
  cp "$WORK/$1" "$FIGURES/$2"
  echo "$FIGURES/$2"
}
for name in curves boxes archives coverage-vs-paper lineage; do
  copy "reports/tutorial/figures/ground-$name.png" "tutorial-ground-$name.png"
done
copy reports/study/figures/ground-progression.png tutorial-study-ground-progression.png
copy reports/study/figures/design-change.png tutorial-study-design-change.png
copy reports/study/figures/human-archives.png tutorial-study-human-archives.png
copy reports/study/figures/design-space.png tutorial-study-design-space.png
