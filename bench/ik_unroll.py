"""The lane pool's speed and compile against IK's unroll (`kinematics.IK_UNROLL`).

For each unroll (an integer, or `all`) a fresh process (`compile_time.measure_fresh`,
an empty cache) sets `kinematics.IK_UNROLL`, compiles the bench's CPU lane pool
(`hgjax.bench.run_hgjax`, the study's concave-cube trials, the devices and width
`hgjax bench` would use) and times it, compile excluded; the values take turns
`--repeat` times, and the medians are printed last.

Usage: python bench/ik_unroll.py [--trials 1024] [--repeat 3] UNROLL [UNROLL ...]
  e.g. python bench/ik_unroll.py 1 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compile_time  # noqa: E402

ROOT = compile_time.ROOT


def measure(unroll: str, trials: int) -> dict:
    from hgjax.host import cores

    cores.every_core()
    import jax

    from hgjax import bench
    from hgjax.trial import kinematics

    kinematics.IK_UNROLL = True if unroll == "all" else int(unroll)
    rows = bench.concave_cube_trials(trials)
    devices = jax.devices("cpu")
    _, wall, compile_s, _ = bench.run_hgjax(
        rows, devices, lanes=bench.pool_lanes(devices, len(rows), clustered=True)
    )
    return {"trials_per_s": len(rows) / wall, "compile_s": compile_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("unroll", nargs="+")
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(args.unroll[0], args.trials)))
        return
    got: dict[str, list[dict]] = {u: [] for u in args.unroll}
    for _ in range(args.repeat):
        for u in args.unroll:
            r = compile_time.measure_fresh(ROOT, __file__, ["--trials", str(args.trials), u])
            got[u].append(r)
            print(f"unroll {u}: {r['trials_per_s']:.1f} trials/s, compile {r['compile_s']:.1f} s")
    print()
    for u, rs in got.items():
        rate = statistics.median(r["trials_per_s"] for r in rs)
        comp = statistics.median(r["compile_s"] for r in rs)
        print(f"unroll {u}: median {rate:.1f} trials/s, compile {comp:.1f} s")


if __name__ == "__main__":
    main()
