"""Where a rerun's program start goes: jit's trace, lowering and XLA compile against
`jax.export` (the lowered program kept on disk) and the persistent compilation cache.

Builds the model and the first chunk of SWEEP as `hgjax run` does, then times, in this
process: `fn.trace`, `.lower()`, `.compile()` of the jitted batch (the persistent XLA
cache in HGJAX_CACHE serving the compile when filled), that executable serialised and
loaded again (`jax.experimental.serialize_executable`), then `jax.export` of the same
function over its flat leaves, `serialize`, `deserialize`, and `jit(exported.call)`'s
trace, lower and compile. Run it twice with the same HGJAX_CACHE (empty, then filled)
to see a cold and a warm start.

Usage: HGJAX_CACHE=DIR python bench/warm_program.py SWEEP
"""

from __future__ import annotations

import sys
import time

t_import = time.perf_counter()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import sweep_program  # noqa: E402
from jax.experimental import serialize_executable  # noqa: E402

from hgjax.host import program  # noqa: E402
from hgjax.host.sweep import load_sweep  # noqa: E402
from hgjax.trial import rollout  # noqa: E402


def timed(label, fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    print(f"{label:<28} {time.perf_counter() - t:7.3f} s", flush=True)
    return out


def main(path: str) -> None:
    print(f"{'import':<28} {time.perf_counter() - t_import:7.3f} s")
    program.enable_compilation_cache()
    devices = jax.local_devices()
    built = sweep_program.build(load_sweep(path), devices=devices, timed=timed)
    first = sweep_program.first_chunk(built, devices)
    fn, args = first.fn, first.args

    traced = timed("jit trace", fn.trace, *args)
    lowered = timed("jit lower", traced.lower)
    jitted = timed("jit compile", lowered.compile)
    blob, in_tree, out_tree = timed("serialize executable", serialize_executable.serialize, jitted)
    print(f"{'executable':<28} {len(blob) / 1e6:7.2f} MB")
    load = serialize_executable.deserialize_and_load
    loaded = timed("load executable", load, blob, in_tree, out_tree)
    try:  # seen: NOT_FOUND: Function add_convert_fusion not found, when the XLA cache served
        ran = timed("first chunk", lambda: jax.block_until_ready(loaded(*args)))
    except jax.errors.JaxRuntimeError as err:
        print(f"the loaded executable does not run: {err}")
        ran = None

    leaves, tree = jax.tree.flatten(args)
    flat = jax.jit(lambda *leaves: fn(*tree.unflatten(leaves)))
    jax.export.register_namedtuple_serialization(rollout.Result, serialized_name="Result")
    exported = timed("export (trace cached)", lambda: jax.export.export(flat)(*leaves))
    blob = timed("serialize", exported.serialize)
    print(f"{'blob':<28} {len(blob) / 1e6:7.2f} MB")
    back = timed("deserialize", jax.export.deserialize, blob)
    call = jax.jit(back.call)
    traced = timed("export call trace", call.trace, *leaves)
    lowered = timed("export call lower", traced.lower)
    compiled = timed("export call compile", lowered.compile)
    res = timed("first chunk", lambda: jax.block_until_ready(compiled(*leaves)))
    pairs = zip(jax.tree.leaves(ran), jax.tree.leaves(res), strict=True) if ran else []
    same = ran is not None and all(bool((a == b).all()) for a, b in pairs)
    print("outcomes", jnp.bincount(res.outcome).tolist(), "same results:", same)


if __name__ == "__main__":
    main(sys.argv[1])
