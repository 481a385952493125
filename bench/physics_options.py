"""What MJX's options do to one physics step's program: its size and its compile, cold.

One `mjx.step` of the physics model (`scenes.physics.physics_model`) of an object,
batched over 2 hands with `jax.vmap`, jitted, lowered and compiled in a fresh process
per variant (no persistent cache): the model as `scenes.physics` builds it, and the same
with one option changed. The step is what the physics trial's program repeats at its one
call site (`hgjax.trial.physics.run`), so what a variant saves here it saves there.

Usage:
  python bench/physics_options.py [--object concave_cube] [--variants base cg ...] [--lower-only]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

VARIANTS = {
    "base": "scenes.physics as built",
    "point": "condim 3, pyramidal cones, impratio 1 (the contact model before 1485f41)",
    "pyramidal": "pyramidal cones (condim 4, impratio 10)",
    "cg": "CG solver instead of Newton",
    "nolimit": "joint limits disabled (mjDSBL_LIMIT)",
    "nowarmstart": "solver warm start disabled",
    "contacts4": "max_contact_points 4 instead of 8",
}


def build(obj: str, variant: str):
    import mujoco

    from scenes import decompose
    from scenes import physics as scene
    from scenes.scene import build_scene

    coacd = decompose.Coacd(threshold=0.2)
    pieces = decompose.pieces(build_scene(obj).mesh, coacd)
    m = scene.physics_model(pieces, max_contact_points=4 if variant == "contacts4" else 8)
    if variant == "point":
        m.geom_condim[:] = 3
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        m.opt.impratio = 1.0
    elif variant == "pyramidal":
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    elif variant == "cg":
        m.opt.solver = mujoco.mjtSolver.mjSOL_CG
    elif variant == "nolimit":
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    elif variant == "nowarmstart":
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_WARMSTART
    return m


def measure(obj: str, variant: str, compile_too: bool = True) -> dict:
    import jax

    from hgjax.trial.physics import mjx

    m = build(obj, variant)
    mx = mjx.put_model(m)
    d = jax.vmap(lambda _: mjx.make_data(mx))(jax.numpy.arange(2))
    fn = jax.jit(jax.vmap(lambda d: mjx.step(mx, d)))
    t0 = time.perf_counter()
    lowered = fn.trace(d).lower()
    t1 = time.perf_counter()
    if compile_too:
        lowered.compile()
    t2 = time.perf_counter()
    text = lowered.as_text()
    return {
        "lower_s": t1 - t0,
        "compile_s": t2 - t1,
        "ops": len(re.findall(r"= stablehlo\.|^\s*stablehlo\.", text, re.M)),
        "geoms": int(m.ngeom),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="concave_cube")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--lower-only", action="store_true", help="sizes only, no XLA compile")
    ap.add_argument("--measure", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(*args.measure, not args.lower_only)))
        return 0
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    base = None
    for v in args.variants:
        env = dict(os.environ)
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        out = subprocess.run(
            [sys.executable, __file__, "--measure", args.object, v]
            + (["--lower-only"] if args.lower_only else []),
            capture_output=True, text=True, env=env, check=False,
        )  # fmt: skip
        if out.returncode != 0:
            print(f"{v}: failed\n{out.stderr[-2000:]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        base = base or r
        print(
            f"{v:<12} lower {r['lower_s']:5.1f} s  compile {r['compile_s']:6.1f} s  "
            f"{r['ops']:6d} ops ({r['ops'] / base['ops']:.2f} of {args.variants[0]}'s)  "
            f"{VARIANTS[v]}",
            flush=True,
        )
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
