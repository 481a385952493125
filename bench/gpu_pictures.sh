#!/usr/bin/env bash
# The study cold as a user runs it by default (the typical trials' pictures drawn), on a
# GPU machine, for this tree and each tree named after it, taking turns, ROUNDS rounds
# (default 2): each run from an empty compile cache, `hgjax run --profile`; a short table
# last (wall, compile, trials, pictures, report); ARGS adds to `hgjax run`'s arguments
# (ARGS=--no-pictures: the study cold without them). Run from the repository root with the
# wheels in .whl/ (bench/gpu_setup.sh) and the other trees exported beside it, e.g.
#   git archive REV | tar -x -C ../old; bash bench/gpu_pictures.sh ../old
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu}
source "$(dirname "$0")/gpu_setup.sh"
here=$PWD
trees=("$here" "$@")
for round in $(seq "${ROUNDS:-2}"); do
  for i in "${!trees[@]}"; do
    tree=${trees[$i]}
    name=$(cat "$tree/REVISION" 2>/dev/null || basename "$tree")
    rm -rf "$HGJAX_CACHE" /tmp/pictures-run
    start=$(date +%s.%N)
    (cd "$tree" && PYTHONPATH=/tmp/site:$tree python3 -m hgjax.cli run sweeps/paper.toml \
      --out /tmp/pictures-run --no-progress --profile ${ARGS:-}) > "$OUT/pictures-$name-$round.txt" 2>&1
    echo "wall, process start to exit: $(wall $start) s" >> "$OUT/pictures-$name-$round.txt"
    echo "$name round $round: $(grep -h 'trials in' "$OUT/pictures-$name-$round.txt")" \
      "$(grep -h 'wall,' "$OUT/pictures-$name-$round.txt")"
    grep -E "^(compile|trials|pictures|report|first trial at) " "$OUT/pictures-$name-$round.txt"
  done
done
