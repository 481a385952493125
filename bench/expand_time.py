"""How long a sweep's expansion into trials takes (`hgjax.host.sweep.expand`), here and in
another tree, side by side.

Each run is a fresh process importing hgjax from its tree alone (`python -P`,
`PYTHONPATH`), loading SWEEP and expanding it three times; its best CPU time counts. The
trees take turns `--repeat` times; the medians and their ratio are printed. TREE is a
directory holding another revision (`git archive REV | tar -x -C TREE`).

Usage: python bench/expand_time.py [--sweep sweeps/paper.toml] [--repeat 5] [--against TREE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE = """
import sys, time
from hgjax.host.sweep import expand, load_sweep
sweep, best = load_sweep(sys.argv[1]), float("inf")
for _ in range(3):
    t = time.process_time()
    expand(sweep)
    best = min(best, time.process_time() - t)
print(best)
"""


def once(tree: Path, sweep: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, "-P", "-c", CODE, str(sweep)], env=env, capture_output=True, text=True
    )
    if out.returncode != 0:
        sys.exit(f"expand_time: {tree} failed:\n{out.stderr[-2000:]}")
    return float(out.stdout.split()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(ROOT / "sweeps" / "paper.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--against", metavar="TREE", help="another revision's tree")
    args = ap.parse_args()
    trees = {"this tree": ROOT}
    if args.against:
        trees[args.against] = Path(args.against).resolve()
    times: dict[str, list[float]] = {name: [] for name in trees}
    for _ in range(args.repeat):
        for name, tree in trees.items():
            times[name].append(once(tree, Path(args.sweep).resolve()))
    base = statistics.median(times["this tree"])
    for name, runs in times.items():
        median = statistics.median(runs)
        every = ", ".join(f"{t:.3f}" for t in runs)
        print(f"{name:<24} {median:.3f} s CPU ({median / base:.2f}), runs {every}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
