#!/usr/bin/env bash
# The study cold (an empty compile cache, `hgjax run sweeps/paper.toml --profile`) on a
# GPU machine for each variant named, the variants taking turns, ROUNDS rounds (default
# 2); a short table last. A variant is 'NAME TREE [VAR=VALUE ...]': a tree exported
# beside this one (`git archive REV | tar -x -C DIR`; . for this tree) and environment
# variables for its runs. SWEEP replaces the study (sweeps/paper.toml); ARGS adds to `hgjax run`'s arguments (e.g. --no-pictures).
# Run from the repository root with the wheels in .whl/ (bench/gpu_setup.sh), e.g.
#   ARGS=--no-pictures bash bench/gpu_cold.sh 'new .' 'old ../old' \
#     'new-noprealloc . XLA_PYTHON_CLIENT_PREALLOCATE=false'
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu}
source "$(dirname "$0")/gpu_setup.sh"
for round in $(seq "${ROUNDS:-2}"); do
  for spec in "$@"; do
    read -r name tree envs <<< "$spec"
    tree=$(cd "$tree" && pwd)
    log="$OUT/cold-$name-$round.txt"
    rm -rf "$HGJAX_CACHE" /tmp/cold-run
    start=$(date +%s.%N)
    (cd "$tree" && env ${envs:-} PYTHONPATH=/tmp/site:$tree python3 -m hgjax.cli run \
      "${SWEEP:-sweeps/paper.toml}" --out /tmp/cold-run --no-progress --profile ${ARGS:-}) > "$log" 2>&1
    echo "wall, process start to exit: $(wall $start) s" >> "$log"
  done
done
printf "%-24s %s\n" variant \
  "wall | import backend model trace lower compile trials pictures report | first trial"
for spec in "$@"; do
  read -r name _ <<< "$spec"
  for round in $(seq "${ROUNDS:-2}"); do
    log="$OUT/cold-$name-$round.txt"
    parts=$(for p in import backend model trace lower compile trials pictures report; do
      v=$(grep -m1 -E "^$p +" "$log" | awk '{print $2}'); echo "${v:--}"; done | tr '\n' ' ')
    printf "%-24s %s | %s| %s\n" "$name/$round" "$(grep -m1 'wall,' "$log" | awk '{print $(NF-1)}')" \
      "$parts" "$(grep -m1 '^first trial at' "$log" | awk '{print $4}')"
  done
done
