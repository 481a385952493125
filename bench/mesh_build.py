"""A sweep's cold mesh build (`checks.scenes_of`, an empty cache), with each built-in
built once a process (`scenes.objects._built`, the default) against built at every
scale, side by side: fresh processes taking turns, medians and their ratio last.

Usage: python bench/mesh_build.py [--sweep sweeps/paper.toml] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time


def measure(sweep_path: str, once: bool) -> float:
    from hgjax.host import checks
    from hgjax.host.sweep import load_sweep
    from scenes import objects

    if not once:  # every scale builds its own
        objects._built = objects._built.__wrapped__
    sweep = load_sweep(sweep_path)
    trials = checks.trials_of(sweep)
    t0 = time.perf_counter()
    checks.scenes_of(sweep, trials)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="sweeps/paper.toml")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--measure", choices=("once", "every"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(args.sweep, args.measure == "once")))
        return
    got: dict[str, list[float]] = {"once": [], "every": []}
    for _ in range(args.repeat):
        for way in got:
            with tempfile.TemporaryDirectory(prefix="hgjax-mesh-") as cache:
                env = dict(os.environ, HGJAX_CACHE=cache)
                cmd = [sys.executable, __file__, "--sweep", args.sweep, "--measure", way]
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            got[way].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"{way:>5}: {got[way][-1]:.3f} s", flush=True)
    once, every = (statistics.median(got[w]) for w in ("once", "every"))
    print(f"\nmesh build of {args.sweep}, cold: built once {once:.3f} s, at every scale "
          f"{every:.3f} s ({once / every:.2f}x)")  # fmt: skip


if __name__ == "__main__":
    main()
