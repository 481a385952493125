#!/usr/bin/env bash
# Every GPU figure hgjax reports, in one device call (about 6 minutes on one H100):
#   1. the whole study cold (an empty compile cache) and warm (the cache of the cold run),
#      without the typical trials' pictures (--no-pictures), and a check that both tables agree;
#      then cold again as a user runs it by default, with the pictures;
#   2. the bench on the study's concave-cube experiment (2,800 trials; CPU references on
#      a 200-trial subset), with its lane-pool cast A/B and --scaling;
#   3. the bench on every trial of the study (--study: 14,800 on the GPU and on the CPU's
#      lane pool, the references on a 200-trial subset spread over its experiments).
# SCALING= (set, empty) leaves --scaling out. Run from the repository root with wheels for what the GPU image lacks in .whl/
# (../shared/tools/device_wheels.sh .whl rtree). Results land in $OUT; a short table last.
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu}
source "$(dirname "$0")/gpu_setup.sh"

for run in cold warm; do
  echo "== study, $run compile cache"
  [ $run = cold ] && rm -rf "$HGJAX_CACHE"
  start=$(date +%s.%N)
  hgjax run sweeps/paper.toml --out /tmp/paper-$run --no-progress --no-pictures ${PROFILE:-} \
    2>&1 | tee "$OUT/study-$run.txt"
  echo "wall, process start to exit: $(wall $start) s" | tee -a "$OUT/study-$run.txt"
done
echo "== study, cold compile cache, with the typical trials' pictures (the default)"
rm -rf "$HGJAX_CACHE"
start=$(date +%s.%N)
hgjax run sweeps/paper.toml --out /tmp/paper-pictures --no-progress ${PROFILE:-} \
  2>&1 | tee "$OUT/study-pictures.txt"
echo "wall, process start to exit: $(wall $start) s" | tee -a "$OUT/study-pictures.txt"
cp /tmp/paper-pictures/trials/pictures.json "$OUT/pictures.json" 2>/dev/null
cp /tmp/paper-cold/report.md "$OUT/report.md"
cp /tmp/paper-cold/run.json "$OUT/run-cold.json"
cmp /tmp/paper-cold/trials.parquet /tmp/paper-warm/trials.parquet && echo "cold and warm tables identical"

echo "== bench"
hgjax bench --trials 2800 ${SCALING---scaling} --json "$OUT/bench.json" 2>&1 | tee "$OUT/bench.txt"
echo "== bench, the study's trials"
hgjax bench --study --json "$OUT/bench-study.json" 2>&1 | tee "$OUT/bench-study.txt"

echo "== summary"
cat "$OUT/gpu.txt"
grep -h -E "trials in|wall," "$OUT/study-cold.txt" "$OUT/study-warm.txt" "$OUT/study-pictures.txt"
grep -h -E "×" "$OUT/bench.txt" | tail -12
sed -n '/^path/,/^$/p' "$OUT/bench.txt" "$OUT/bench-study.txt"
