"""The study's compiled program's fusions, counted by where in the program they come from.

Compiles the program `hgjax run SWEEP` compiles (`compile_time.measure`'s steps, on one
CPU device unless `JAX_NUM_CPU_DEVICES` says otherwise) and counts the optimised HLO's
fusions (each one kernel XLA:CPU emits and compiles) by the first `--depth` parts of
their op names: e.g. `jit(fn)/while/body/cond/branch_1_fun` is the lane pool's refill,
`jit(fn)/while/body/while/body` its step loop. Compile time follows the kernels' count
more closely than the ops'.

Usage: python bench/fusions.py [--sweep sweeps/paper.toml] [--depth 5]
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import tempfile

import sweep_program


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="sweeps/paper.toml")
    ap.add_argument("--depth", type=int, default=5)
    args = ap.parse_args()
    os.environ.setdefault("JAX_NUM_CPU_DEVICES", "1")
    with tempfile.TemporaryDirectory(prefix="hgjax-fusions-") as tmp:
        os.environ["HGJAX_CACHE"] = tmp
        import jax

        from hgjax.host.sweep import load_sweep

        devices = jax.local_devices()
        first = sweep_program.first_chunk(sweep_program.build(load_sweep(args.sweep)), devices)
        text = first.fn.trace(*first.args).lower().compile().as_text()
    lines = [line for line in text.splitlines() if re.search(r"= \S+ fusion\(", line)]
    fusions = [(re.findall(r'op_name="([^"]*)"', line) or [""])[0] for line in lines]
    counts = collections.Counter("/".join(name.split("/")[: args.depth]) or "?" for name in fusions)
    print(f"{args.sweep}: {len(fusions)} fusions, {len(devices)} x {devices[0].platform}")
    for where, n in counts.most_common():
        print(f"{n:6d}  {where}")


if __name__ == "__main__":
    main()
