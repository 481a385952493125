#!/usr/bin/env bash
# Physics sensing on a GPU, in one device call (meant to end within 8 minutes on one H100):
#   1. sweeps/physics.toml: the study's concave-cube and capped-cylinder experiments with
#      physics sensing beside geometric sensing (both controllers), cold compile cache;
#   2. hgjax bench --physics: physics trials/s of hgjax on the GPU against MuJoCo C's
#      mujoco.rollout on every core of the host, the same model and number of steps;
#   3. a short table last: success per experiment and controller, and held.
# Sizing, from CPU measurements (no GPU run yet): a batch of physics trials runs until its
# longest trial ends, and in the quick sweep 37% of the concave cube's trials ran to the
# 400 s timeout (geometric; physics probes take similar simulated time), i.e. 100,000 MJX
# steps of 4 ms, whatever the batch. So the wall is set by t_max and the time per step of
# a batch, not by the trial count: at an assumed 1-2 ms per step for a few hundred trials
# (latency-bound; the issue measured 6.3 ms per step at batch 8,192 with 32 pieces) each
# physics program takes 100-200 s, two programs plus compiles about 5-7 minutes. Hence
# 140 trials per physics experiment, and timeouts that end the call in time if that
# guess is wrong (the run then leaves no table: its chunk is the whole experiment).
# Run from the repository root with wheels for what the GPU image lacks in .whl/
# (../shared/tools/device_wheels.sh .whl rtree coacd). Results land in $OUT.
set -uo pipefail
OUT=${OUT:-/tmp/hgjax-gpu-physics}
source "$(dirname "$0")/gpu_setup.sh"

echo "== sweeps/physics.toml, cold compile cache"
rm -rf "$HGJAX_CACHE"
start=$(date +%s.%N)
timeout 380 python3 -m hgjax.cli run sweeps/physics.toml --out /tmp/physics --no-progress \
  --no-pictures 2>&1 | tee "$OUT/physics.txt"
echo "wall, process start to exit: $(wall $start) s" | tee -a "$OUT/physics.txt"
cp /tmp/physics/report.md /tmp/physics/run.json /tmp/physics/trials.parquet "$OUT/" 2>/dev/null

echo "== bench --physics"
timeout 90 python3 -m hgjax.cli bench --physics --trials 64 --json "$OUT/bench-physics.json" \
  2>&1 | tee "$OUT/bench-physics.txt"

echo "== summary"
cat "$OUT/gpu.txt"
grep -h -E "trials in|wall," "$OUT/physics.txt"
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
