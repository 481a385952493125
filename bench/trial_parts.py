"""Compile and run time of each part of the trial program, each jitted alone on one batch.

The parts are those the compiled study is made of: a trial's start (`rollout.init`: the
first touch), one control step (`rollout.step`), one probe (`probe.probe`), one IK
(`kinematics.ik`), one 6-ray cast through the clusters and the controller
(`rollout.control`), each `vmap`ped over the same lanes of the study's concave-cube trials
(default 32, the CPU's lane pool). For each: trace + lower and XLA-compile CPU time, the
lowered program's ops, and the wall and CPU time of one call (mean of `--calls` after a
warm-up). CPU time is the steadier measure on a shared machine.

Usage: python bench/trial_parts.py [--lanes 32] [--calls 20] [PART ...]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import sweep_program

from hgjax.bench import PAPER
from hgjax.host import checks
from hgjax.host.sweep import load_sweep
from hgjax.trial import kinematics, probe, rollout

PARTS = ("init", "step", "probe", "ik", "cast", "control")


def batch(lanes: int):
    """The model, parameters and inputs of the first `lanes` concave-cube trials of the
    study, the model built as `hgjax run` builds it."""
    sweep = load_sweep(PAPER)
    trials = checks.trials_of(sweep)
    built = sweep_program.build(sweep, trials[trials["experiment"] == "concave_cube"])
    rows, params = built.chunks(lanes)[0]
    return built.model, params, built.inputs(rows, lanes)


def functions(model, params, inputs):
    """Each part as (function, arguments), on the lanes' states after their first touch."""
    lanes = jax.vmap
    s = jax.jit(lanes(lambda i: rollout.init(model, params, i)))(inputs)
    pose = lanes(rollout._pose)(inputs)
    move = jnp.ones(s.at.x.shape[:2], bool)
    dx = jnp.full_like(s.at.x, 0.002)

    def cast(m, pose, x, n):
        def one(pose, x, n):
            rays = jnp.concatenate([x, x, x]), jnp.concatenate([-n, -n, -n])
            return probe._cast(m, pose, *rays, jnp.full(3 * x.shape[0], 0.01, x.dtype))

        return lanes(one)(pose, x, n)

    return {
        "init": (
            lambda m, p, i: lanes(lambda i: rollout.init(m, p, i))(i),
            (model, params, inputs),
        ),
        "step": (
            lambda m, p, i, s: lanes(lambda i, s: rollout.step(m, p, i, s))(i, s),
            (model, params, inputs, s),
        ),
        "probe": (
            lambda m, p, pose, at, dx, move: lanes(
                lambda pose, at, dx, move: probe.probe(m, p, pose, at, dx, move)
            )(pose, at, dx, move),
            (model, params, pose, s.at, dx, move),
        ),
        "ik": (
            lambda h, q, x: lanes(lambda q, x: kinematics.ik(h, q, x))(q, x),
            (model.hand, s.at.q, s.at.x),
        ),
        "cast": (cast, (model, pose, s.at.x, s.at.n)),
        "control": (
            lambda m, p, i, s: lanes(lambda i, s: rollout.control(m, p, i, s))(i, s),
            (model, params, inputs, s),
        ),
    }


def measure(fn, args, calls: int) -> dict:
    c0 = time.process_time()
    lowered = jax.jit(fn).trace(*args).lower()
    c1 = time.process_time()
    compiled = lowered.compile()
    c2 = time.process_time()
    jax.block_until_ready(compiled(*args))
    w, c = time.perf_counter(), time.process_time()
    for _ in range(calls):
        jax.block_until_ready(compiled(*args))
    return {
        "trace_lower_cpu_s": c1 - c0,
        "compile_cpu_s": c2 - c1,
        "ops": lowered.as_text().count("stablehlo."),
        "call_ms": (time.perf_counter() - w) / calls * 1e3,
        "call_cpu_ms": (time.process_time() - c) / calls * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=32)
    ap.add_argument("--calls", type=int, default=20)
    ap.add_argument("parts", nargs="*", metavar="PART", help=f"of {', '.join(PARTS)} (default all)")
    args = ap.parse_args()
    unknown = sorted(set(args.parts) - set(PARTS))
    if unknown:
        ap.error(f"no part {', '.join(unknown)}; the parts are {', '.join(PARTS)}")
    fns = functions(*batch(args.lanes))
    print(f"{args.lanes} lanes, {jax.devices()[0].device_kind}")
    head = ("part", "trace+lower", "compile", "ops", "call ms", "call CPU ms")
    print("{:<8} {:>11} {:>8} {:>6} {:>8} {:>11}".format(*head))
    for name in args.parts or PARTS:
        r = measure(*fns[name], args.calls)
        print(
            f"{name:<8} {r['trace_lower_cpu_s']:>10.2f}s {r['compile_cpu_s']:>7.2f}s {r['ops']:>6} "
            f"{r['call_ms']:>8.2f} {r['call_cpu_ms']:>11.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
