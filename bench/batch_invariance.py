"""Does a trial's result depend on the batch it runs in? One program, two batch sizes.

Runs the first `--small` trials of `tests/test_runner.py`'s tiny sweep (both controllers
on the sphere and the concave cube, float32, as the runner does) in a batch of all 16
and in a batch of `--small`, each `jax.jit(rollout.batch)` compiled with the XLA compiler
options given (`--option NAME=VALUE`, none by default; `XLA_FLAGS` from the environment
apply to both). Prints which of the small batch's trials end otherwise, and, stepping
both batches from `rollout.fresh` one `rollout.step` at a time, the first step after
which their states differ and in which leaves. hgjax's tables rest on there being none
(`tests/test_runner.py`: chunking changes nothing).

Usage: python bench/batch_invariance.py [--small 3] [--steps 6] [--option NAME=VALUE ...]
  e.g. python bench/batch_invariance.py --option xla_cpu_use_fusion_emitters=false
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np
import sweep_program

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        return text


def _host(tree):
    def leaf(a):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            return np.asarray(jax.random.key_data(a))
        return np.asarray(a)

    return jax.tree.map(leaf, tree)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", type=int, default=3)
    ap.add_argument("--steps", type=int, default=6, help="steps to compare one by one")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    options = {k: _value(v) for k, _, v in (o.partition("=") for o in args.option)}
    jax.config.update("jax_enable_x64", False)
    from test_runner import TINY

    from hgjax.host.sweep import parse_sweep
    from hgjax.trial import rollout

    built = sweep_program.build(parse_sweep(TINY, "tiny.toml"))
    model = built.model
    (rows, params), *_ = built.chunks(len(built.trials))
    inputs = built.inputs(rows, len(rows))
    k = args.small
    take = lambda n: jax.tree.map(lambda a: a[:n], inputs)  # noqa: E731
    batch = jax.jit(rollout.batch, compiler_options=options)
    whole, small = (_host(batch(model, params, take(n))) for n in (len(rows), k))
    moved = [
        i
        for i in range(k)
        if whole.n_probes[i] != small.n_probes[i] or not np.array_equal(whole.x[i], small.x[i])
    ]
    print(f"options {options or '(none)'}: of the first {k} trials, batch {len(rows)} against {k}")
    for i in moved:
        far = np.abs(whole.x[i] - small.x[i]).max()
        print(
            f"  trial {i} ends otherwise: probes {whole.n_probes[i]} / {small.n_probes[i]}, "
            f"final contacts {far:.3g} m apart"
        )
    if not moved:
        print("  every trial ends alike, to the bit")
    fresh = jax.jit(jax.vmap(lambda i: rollout.fresh(model, params, i)), compiler_options=options)
    step = jax.jit(
        jax.vmap(lambda i, s: rollout.step(model, params, i, s)), compiler_options=options
    )
    states = [fresh(take(n)) for n in (len(rows), k)]
    for t in range(args.steps + 1):
        a, b = (_host(s) for s in states)
        paths = jax.tree_util.tree_flatten_with_path(a)[0]
        differ = [
            jax.tree_util.keystr(p)
            for (p, x), y in zip(paths, jax.tree.leaves(b), strict=True)
            if not np.array_equal(x[:k], y)
        ]
        if differ:
            print(f"  the states first differ after step {t}: {', '.join(differ)}")
            return 1
        states = [step(take(n), s) for n, s in zip((len(rows), k), states, strict=True)]
    print(f"  the states agree for {args.steps} steps")
    return 1 if moved else 0


if __name__ == "__main__":
    sys.exit(main())
