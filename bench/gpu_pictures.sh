#!/usr/bin/env bash
# The study cold as a user runs it by default (the typical trials' pictures drawn), on a
# GPU machine, for this tree and each tree named after it, taking turns: `gpu_cold.sh`
# with each tree a variant named by its REVISION file (else its folder), ROUNDS rounds
# (default 2), ARGS added to `hgjax run`'s arguments (ARGS=--no-pictures: the study cold
# without them). Run from the repository root with the wheels in .whl/
# (bench/gpu_setup.sh) and the other trees exported beside it, e.g.
#   git archive REV | tar -x -C ../old; bash bench/gpu_pictures.sh ../old
set -uo pipefail
specs=()
for tree in . "$@"; do
  specs+=("$(cat "$tree/REVISION" 2>/dev/null || basename "$(cd "$tree" && pwd)") $tree")
done
exec bash "$(dirname "$0")/gpu_cold.sh" "${specs[@]}"
