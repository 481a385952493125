"""Does a trial's result depend on the batch it runs in? One program, two batch sizes.

Runs the first `--small` trials of `tests/test_runner.py`'s tiny sweep (both controllers
on the sphere and the concave cube, float32, as the runner does) in a batch of all 16
and in a batch of `--small`, each `jax.jit(rollout.batch)` compiled with the XLA compiler
options given (`--option NAME=VALUE`, none by default; `XLA_FLAGS` from the environment
apply to both). Prints which of the small batch's trials end otherwise, and, stepping
both batches from `rollout.fresh` one `rollout.step` at a time, the first step after
which their states differ and in which leaves. hgjax's tables rest on there being none
(`tests/test_runner.py`: chunking changes nothing).

With `--batches N,M,...` it instead runs the 16 trials repeated to fill a batch of each
size (the first, at least 16, the reference) and prints, per size, which of its trials
end otherwise than their own trial in the reference (trial i is the sweep's i mod 16):
which batch widths a trial's floats depend on.

Usage: python bench/batch_invariance.py [--small 3] [--steps 6] [--option NAME=VALUE ...]
       python bench/batch_invariance.py --batches 16,8,24,32,40,48,64 [--option ...]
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
    ap.add_argument("--batches", help="batch sizes to compare, the first the reference")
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
    if args.batches:
        return _batches(batch, model, params, inputs, [int(n) for n in args.batches.split(",")])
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


def _batches(batch, model, params, inputs, sizes: list[int]) -> int:
    """The trials repeated to fill each batch of `sizes`: which of each batch's trials end
    otherwise than their own trial in the first size's batch (trial i of a batch is trial
    i mod 16 of the sweep, so every copy is compared, wherever in the batch it runs)."""
    whole = len(inputs.seed)
    if sizes[0] < whole:
        sys.exit(f"batch_invariance: the reference batch must hold all {whole} trials")

    def filled(n):
        return jax.tree.map(lambda a: np.resize(np.asarray(a), (n, *a.shape[1:])), inputs)

    ends = {}
    for n in sizes:
        res = _host(batch(model, params, filled(n)))
        ends[n] = (res.n_probes, res.x)
    (pa, xa), moved_any = ends[sizes[0]], False
    for n in sizes[1:]:
        pb, xb = ends[n]
        moved = [
            i
            for i in range(n)
            if pa[i % whole] != pb[i] or not np.array_equal(xa[i % whole], xb[i])
        ]
        moved_any |= bool(moved)
        print(
            f"batch {sizes[0]} against {n} ({whole} trials repeated): "
            f"{len(moved)} of {n} end otherwise {moved[:12]}"
        )
    return 1 if moved_any else 0


if __name__ == "__main__":
    sys.exit(main())
