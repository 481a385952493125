"""cProfile of the host's parts of a run's start for the study's sweep: expanding the
sweep (`checks.trials_of`) and building the model of its six objects
(`program.make_model`), the top functions by cumulative time.

Usage: python bench/start_profile.py [SWEEP] (default sweeps/paper.toml)
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time

import jax

from hgjax.host import checks, columns, program
from hgjax.host.sweep import load_sweep


def profiled(label: str, fn, *args):
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    out = fn(*args)
    prof.disable()
    print(f"== {label}: {time.perf_counter() - t:.3f} s")
    pstats.Stats(prof).sort_stats("cumulative").print_stats(12)
    return out


def main(path: str) -> None:
    sweep = load_sweep(path)
    trials = profiled("expand the sweep", checks.trials_of, sweep)
    scenes = checks.scenes_of(sweep, trials)
    keys = columns.object_keys(trials)
    profiled("make the model", program.make_model, jax.local_devices(), [scenes[k] for k in keys])


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "sweeps/paper.toml")
