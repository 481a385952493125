"""Why XLA:CPU's loop emitters make a trial's floats depend on its batch (PERFORMANCE.md v25).

A few of the trial's expressions, each `vmap`ped over a batch of 16 and of its first 3
lanes under the given compiler options (default: the loop emitters,
`xla_cpu_use_fusion_emitters=False`), compared lane for lane, bit for bit. With the loop
emitters a row's dot product (`sum(a * b, -1)` over 3) comes out otherwise in the two
batches: LLVM's loop vectorizer runs the 16 lanes through vector code, whose products
reach the reduction's adds through shuffles and are rounded apart, while the 3 lanes run
the scalar loop, whose multiply and add contract into one FMA. XLA_FLAGS pass alongside:
`--xla_backend_extra_options=-force-vector-width=1` (no loop vectorizer) or
`--xla_cpu_max_isa=AVX` (no FMA) make every row equal. `--dump DIR` also writes XLA's
dumps of the dot under DIR/16 and DIR/3: in `*.ir-with-opt.ll` the batch of 16's vector
multiply reaches its adds through a `shufflevector`, the batch of 3's scalar multiply
feeds its add directly (the FMA itself is made later, in LLVM's instruction selection).

Usage: [XLA_FLAGS=...] python bench/contraction.py [--fusion-emitters] [--dump DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import numpy as np

EXPRESSIONS = {
    "cross": ("jnp.cross(a, b)", (3,)),
    "cross of rows, summed": ("jnp.sum(jnp.cross(a - a.mean(0), -b), axis=0)", (2, 3)),
    "dot of rows": ("jnp.sum(a * b, -1)", (2, 3)),
    "moment of unit forces": (
        "jnp.sum(jnp.cross(a - a.mean(0), -b / jnp.linalg.norm(b, axis=-1, keepdims=True)), 0)",
        (2, 3),
    ),
}


def compare(options: dict) -> dict[str, float]:
    """Each expression's largest difference between its batch of 16 and of 3 (0: equal)."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    out = {}
    for name, (text, shape) in EXPRESSIONS.items():
        f = eval(f"lambda a, b: {text}", {"jnp": jnp})  # noqa: S307 - our own table
        args = [jnp.asarray(rng.standard_normal((16, *shape)), jnp.float32) for _ in range(2)]
        g = jax.jit(jax.vmap(f), compiler_options=options)
        whole = np.asarray(g(*args))[:3]
        small = np.asarray(g(*(a[:3] for a in args)))
        out[name] = float(np.abs(whole - small).max())
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fusion-emitters", action="store_true", help="XLA's default emitters")
    ap.add_argument("--dump", metavar="DIR", help="also XLA's dumps of the dot, each batch")
    args = ap.parse_args()
    options = {} if args.fusion_emitters else {"xla_cpu_use_fusion_emitters": False}
    print(f"options {options or '(none)'}, XLA_FLAGS {os.environ.get('XLA_FLAGS', '(none)')}")
    for name, far in compare(options).items():
        print(f"  {name:<24} {'equal' if far == 0 else f'differ by up to {far:.3g}'}")
    if args.dump:
        code = (
            "import sys, jax, jax.numpy as jnp; n = int(sys.argv[1]);"
            "a = jnp.ones((n, 2, 3), jnp.float32);"
            f"jax.jit(jax.vmap(lambda a, b: jnp.sum(a * b, -1)), compiler_options={options!r})"
            "(a, a).block_until_ready()"
        )
        for n in (16, 3):
            flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_dump_to={args.dump}/{n}".strip()
            env = {**os.environ, "XLA_FLAGS": flags}
            subprocess.run([sys.executable, "-c", code, str(n)], env=env, check=True)
        print(f"  dumps in {args.dump}/16 and {args.dump}/3 (*.ir-with-opt.ll)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
