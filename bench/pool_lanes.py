"""The CPU lane pool's speed against its width: the study's concave-cube trials on each
lane count, compile excluded, in one process.

Each width is `hgjax bench`'s CPU pool path (`hgjax.bench.run_hgjax`: the program
compiled, warmed by one call, then timed over the trials), on the same evenly spread
trials; the outcomes of every width are checked against the first width's (the pool
changes only the order in which trials run, so they must agree trial for trial).
`--devices N` runs on N CPU devices (`JAX_NUM_CPU_DEVICES`; default one per core, as
`hgjax bench` and `hgjax run` do), the lanes shared among them as the runner shares them.

Usage: python bench/pool_lanes.py [--trials 512] [--lanes 16 32 64 128] [--devices N]
"""

from __future__ import annotations

import argparse
import os


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=512)
    p.add_argument("--lanes", type=int, nargs="+", default=[16, 32, 64, 128])
    p.add_argument("--devices", type=int, default=None)
    args = p.parse_args()
    from hgjax.host import cores

    if args.devices is not None:
        os.environ[cores.VARIABLE] = str(args.devices)
    cores.every_core()  # before JAX is imported
    import jax

    from hgjax.bench import concave_cube_trials, run_hgjax

    rows = concave_cube_trials(args.trials)
    cpus = jax.devices("cpu")
    print(
        f"{len(rows)} concave-cube trials, {os.cpu_count()} cores, {len(cpus)} CPU devices, "
        f"load {os.getloadavg()}"
    )
    print(f"{'lanes':>6} {'trials/s':>9} {'compile s':>9}  outcomes as the first width")
    first = None
    for lanes in args.lanes:
        table, wall, compile_s, _ = run_hgjax(rows, cpus, lanes=lanes)
        first = table if first is None else first
        same = bool((table["outcome"] == first["outcome"]).all())
        print(f"{lanes:>6} {len(rows) / wall:>9.1f} {compile_s:>9.1f}  {same}", flush=True)
    print(f"load {os.getloadavg()}")


if __name__ == "__main__":
    main()
