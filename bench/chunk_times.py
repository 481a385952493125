"""The study's first chunks on trees side by side: compile, then each chunk's run time.

For each tree (a directory holding a revision of hgjax: `git archive REV | tar -x -C DIR`,
or . for this one) a fresh process compiles the program `hgjax run sweeps/paper.toml`
would (one model of every object, the runner's lane pool) and runs the study's first
`--chunks` chunks on it, timing each; the trees take turns `--repeat` times, and the
medians are printed with each tree's ratio to the first. The outcomes of the chunks'
trials are compared across trees (equal, or how many differ).

A tree named `TREE,threads` runs its chunks the other way on the 2-core CPU: one JAX
CPU device, a program of half a chunk, and each chunk's two halves run at once from two
threads (what `program.Program` could do instead of its `shard_map` over one device per
core). XLA_FLAGS and other settings come from the environment, the same for every tree.

Usage: python bench/chunk_times.py [--chunks 3] [--repeat 2] TREE[,threads] [TREE ...]
  e.g. python bench/chunk_times.py . ../old . .,threads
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
from pathlib import Path

import sweep_program

CHUNK = 2048
"""Trials per chunk: the runner's on the 2-core CPU (1,024 a device, two devices)."""
LANES = 64
"""The runner's lanes for that chunk (32 a device)."""


def measure(chunks: int, threads: bool, outcomes: str) -> dict:
    """Compile and run the first `chunks` chunks in this process (hgjax from sys.path)."""
    import threading

    import jax
    import jax.numpy as jnp
    import numpy as np

    from hgjax.host import program
    from hgjax.host.sweep import load_sweep

    sweep = load_sweep(str(Path(__file__).resolve().parents[1] / "sweeps" / "paper.toml"))
    devices = jax.local_devices()
    built = sweep_program.build(sweep, devices=devices)
    model = built.model
    cut = built.chunks(CHUNK)[:chunks]
    share = CHUNK // 2 if threads else CHUNK
    fn, place = program.batch_function(devices, LANES // 2 if threads else LANES)
    first = built.inputs(cut[0][0][:share], share)
    t0 = time.perf_counter()
    compiled = fn.trace(*place(model, cut[0][1], first, jnp.int32(share))).lower().compile()
    compile_s = time.perf_counter() - t0

    def run(rows, params):
        inputs = built.inputs(rows, CHUNK)
        if not threads:
            args = place(model, params, inputs, np.int32(len(rows)))
            return jax.block_until_ready(compiled(*args)).outcome
        halves = [None, None]

        def half(i):
            part = jax.tree.map(lambda a: a[i * share : (i + 1) * share], inputs)
            count = np.int32(np.clip(len(rows) - i * share, 0, share))
            halves[i] = jax.block_until_ready(compiled(model, params, part, count)).outcome

        workers = [threading.Thread(target=half, args=(i,)) for i in range(2)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        return np.concatenate(halves)

    times, ends = [], []
    for rows, params in cut:
        t = time.perf_counter()
        ends.append(np.asarray(run(rows, params))[: len(rows)])
        times.append(time.perf_counter() - t)
    np.save(outcomes, np.concatenate(ends))
    return {"compile_s": compile_s, "chunks_s": times, "devices": len(devices)}


def run_fresh(tree: Path, chunks: int, threads: bool, outcomes: str) -> dict:
    """`measure` in a fresh process importing hgjax from `tree`, an empty cache."""
    with tempfile.TemporaryDirectory(prefix="hgjax-chunks-") as cache:
        env = dict(os.environ, PYTHONPATH=str(tree), HGJAX_CACHE=cache)
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        env["JAX_NUM_CPU_DEVICES"] = "1" if threads else env.get("JAX_NUM_CPU_DEVICES", "2")
        args = ["--measure", str(chunks), outcomes] + (["--threads"] if threads else [])
        out = subprocess.run(
            [sys.executable, __file__, *args], env=env, cwd=tree, capture_output=True, text=True
        )
    if out.returncode != 0:
        sys.exit(f"chunk_times: {tree} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    if sys.argv[1:2] == ["--measure"]:
        chunks, outcomes = int(sys.argv[2]), sys.argv[3]
        print(json.dumps(measure(chunks, "--threads" in sys.argv, outcomes)))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+", help="TREE or TREE,threads")
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    import numpy as np

    trees = list(dict.fromkeys(args.trees))
    got = {t: [] for t in trees}
    with tempfile.TemporaryDirectory(prefix="hgjax-outcomes-") as tmp:
        for r in range(args.repeat):
            for i, tree in enumerate(trees):
                path, _, mode = tree.partition(",")
                saved = str(Path(tmp) / f"{i}-{r}.npy")
                threads = mode == "threads"
                m = run_fresh(Path(path).resolve(), args.chunks, threads, saved)
                got[tree].append(m | {"outcomes": saved})
                chunks = " ".join(f"{s:.2f}" for s in m["chunks_s"])
                print(f"{tree}: compile {m['compile_s']:.2f} s, chunks {chunks} s", flush=True)
        print()
        base = None
        for tree in trees:
            compile_s = statistics.median(m["compile_s"] for m in got[tree])
            run_s = statistics.median(sum(m["chunks_s"]) for m in got[tree])
            ends = np.load(got[tree][0]["outcomes"])
            if base is None:
                base = compile_s, run_s, ends
            differ = int((ends != base[2]).sum())
            print(
                f"{tree[-40:]:<40} compile {compile_s:6.2f} s ({compile_s / base[0]:.2f})"
                f"  chunks {run_s:6.2f} s ({run_s / base[1]:.2f})"
                f"  outcomes differing from the first tree's: {differ} of {len(ends)}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
