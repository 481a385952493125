#!/usr/bin/env bash
# The levers on a GPU's study, in one device call: the study cold under each variant of
# COLD (`gpu_cold.sh`, --no-pictures, ROUNDS rounds), with PICTURES=N N rounds more of
# each as a user runs it (the pictures drawn), then every trial of the study on the lane pool
# under each variant of TRIALS (`gpu_variants.py`, REPEAT rounds; TRIALS= leaves them
# out), and with BENCH=1 `hgjax bench --study`. COLD and TRIALS are ';'-separated
# variants, e.g.
#   COLD='new .;old ../old' TRIALS='base 3700 brute;wide 7400 brute' PICTURES=1 BENCH=1 \
#     bash bench/gpu_levers.sh
# (the defaults are the first call's, PERFORMANCE.md v26). Run from the repository root
# with the wheels in .whl/ (bench/gpu_setup.sh); results in $OUT, short tables last.
set -uo pipefail
here=$(dirname "$0")
OUT=${OUT:-/tmp/hgjax-gpu}
source "$here/gpu_setup.sh"
GRAPHS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL
IFS=';' read -ra cold <<< "${COLD:-base .;llvm-parallel . XLA_FLAGS=--xla_gpu_enable_llvm_module_compilation_parallelism=true;autotune-0 . XLA_FLAGS=--xla_gpu_autotune_level=0}"
IFS=';' read -ra trials <<< "${TRIALS:-base 3700 brute;clustered 3700 clustered;clustered-7400 7400 clustered;clustered-1850 1850 clustered;graphs 3700 brute $GRAPHS;clustered-graphs 3700 clustered $GRAPHS}"
ARGS=--no-pictures ROUNDS=${ROUNDS:-2} timeout 200 bash "$here/gpu_cold.sh" "${cold[@]}" \
  > "$OUT/cold_table.txt" 2>&1
if [ -n "${PICTURES:-}" ]; then  # PICTURES rounds of every COLD variant, pictures drawn
  pictures=(); for v in "${cold[@]}"; do pictures+=("pictures-$v"); done
  ARGS= ROUNDS=$PICTURES timeout 240 bash "$here/gpu_cold.sh" "${pictures[@]}" \
    > "$OUT/cold_pictures.txt" 2>&1
fi
if [ "${TRIALS-x}" != "" ]; then  # TRIALS= (set, empty) leaves them out
  timeout 240 python3 "$here/gpu_variants.py" --repeat "${REPEAT:-2}" "${trials[@]}" \
    > "$OUT/variants.txt" 2>&1
fi
if [ -n "${BENCH:-}" ]; then
  timeout 200 python3 -m hgjax.cli bench --study --json "$OUT/bench-study.json" \
    > "$OUT/bench-study.txt" 2>&1
fi
cat "$OUT/gpu.txt"; grep -A20 '^variant' "$OUT/cold_table.txt"
[ -n "${PICTURES:-}" ] && grep -A20 '^variant' "$OUT/cold_pictures.txt"
[ -f "$OUT/variants.txt" ] && sed -n '/^$/,$p' "$OUT/variants.txt"
[ -n "${BENCH:-}" ] && sed -n '/^path/,/^$/p' "$OUT/bench-study.txt"
exit 0
