#!/usr/bin/env bash
# The levers on a GPU's study, in one device call (about 5 minutes on one H100): the
# study cold under XLA:GPU compile flags (`gpu_cold.sh`, --no-pictures), then every
# trial of the study on the lane pool under widths, casts and flags
# (`gpu_variants.py`). Run from the repository root with the wheels in .whl/
# (bench/gpu_setup.sh); results in $OUT, the two short tables last.
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu}
source "$(dirname "$0")/gpu_setup.sh"
GRAPHS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL
ARGS=--no-pictures ROUNDS=${ROUNDS:-2} timeout 200 bash "$(dirname "$0")/gpu_cold.sh" \
  'base .' \
  'llvm-parallel . XLA_FLAGS=--xla_gpu_enable_llvm_module_compilation_parallelism=true' \
  'autotune-0 . XLA_FLAGS=--xla_gpu_autotune_level=0' > "$OUT/cold_table.txt" 2>&1
timeout 300 python3 "$(dirname "$0")/gpu_variants.py" --repeat "${REPEAT:-2}" \
  'base 3700 brute' 'clustered 3700 clustered' 'clustered-7400 7400 clustered' \
  'clustered-1850 1850 clustered' "graphs 3700 brute $GRAPHS" \
  "clustered-graphs 3700 clustered $GRAPHS" > "$OUT/variants.txt" 2>&1
cat "$OUT/gpu.txt"; tail -7 "$OUT/cold_table.txt"; tail -7 "$OUT/variants.txt"
