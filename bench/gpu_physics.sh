#!/usr/bin/env bash
# Physics sensing on a GPU, in one device call (meant to end within 9 minutes on one H100):
#   1. sweeps/physics-cylinder-cpu.toml (the capped-cylinder half of sweeps/physics.toml at
#      one trial a cell: 28 physics trials beside their 28 geometric twins), cold compile
#      cache, with the profile's split: compile and trials apart, and its table against
#      the CPU's in the README;
#   2. bench/physics_steps.py at batches of 64 and 1,024: MJX hand-steps/s on the card
#      against MuJoCo C on one core (the cube's hull: the step's cost without many pieces);
#   3. hgjax bench --physics: physics trials/s of hgjax on the GPU against MuJoCo C's
#      mujoco.rollout on every core of the host, the same model and number of steps;
#   4. a short table last: success per experiment and controller, and held.
# sweeps/physics.toml itself does not fit one call: its first GPU run (v27, fa17c67) was
# cut off at its 380 s limit before it wrote a table (the concave cube's 110 pieces
# compile one collision function each, 452 s on the CPU; every physics batch steps
# 100,000 times to the 400 s timeout of its slowest trial).
# Run from the repository root with wheels for what the GPU image lacks in .whl/
# (../shared/tools/device_wheels.sh .whl rtree coacd). Results land in $OUT.
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu-physics}
source "$(dirname "$0")/gpu_setup.sh"

echo "== sweeps/physics-cylinder-cpu.toml, cold compile cache"
rm -rf "$HGJAX_CACHE"
start=$(date +%s.%N)
timeout 330 python3 -m hgjax.cli run sweeps/physics-cylinder-cpu.toml --out /tmp/physics \
  --no-progress --no-pictures --profile 2>&1 | tee "$OUT/physics.txt"
echo "wall, process start to exit: $(wall $start) s" | tee -a "$OUT/physics.txt"
cp /tmp/physics/report.md /tmp/physics/run.json /tmp/physics/trials.parquet "$OUT/" 2>/dev/null

for batch in 64 1024; do
  echo "== bench/physics_steps.py --batch $batch"
  timeout 60 python3 bench/physics_steps.py --batch $batch --steps 200 2>&1 \
    | tee -a "$OUT/physics-steps.txt"
done

echo "== bench --physics"
timeout 90 python3 -m hgjax.cli bench --physics --trials 64 --json "$OUT/bench-physics.json" \
  2>&1 | tee "$OUT/bench-physics.txt"

echo "== summary"
cat "$OUT/gpu.txt"
grep -h -E "trials in|wall,|compile|trials " "$OUT/physics.txt"
grep -h -E "steps/s|ratio" "$OUT/physics-steps.txt"
python3 - "$OUT/trials.parquet" <<'PY'
import sys
import pandas as pd
t = pd.read_parquet(sys.argv[1])
t["held"] = t["held"] if "held" in t else float("nan")
g = t.groupby(["experiment", "controller"], sort=False)
s = g.agg(trials=("success", "size"), success=("success", "mean"), held=("held", "sum"))
print(s.assign(success=(100 * s["success"]).round(1)).to_string())
PY
grep -h -E "^\| (hgjax|MuJoCo)|pieces" "$OUT/bench-physics.txt"
