"""How long the physics trial's program takes to lower and compile, cold, per object.

The program is the one `hgjax run sweeps/quick-physics.toml` compiles for each physics
experiment (the cube; the concave cube in its 9 shipped pieces): `rollout.batch` over
that experiment's trials as one batch (physics steps as one batch, `runner`), traced,
lowered and XLA-compiled in a fresh process with no persistent cache. Beside the times:
the lowered program's size (StableHLO characters and ops) and how many times it calls
MJX's collision driver, a count of `mjx.step` call sites' worth of collision code. With
`--run` the compiled program also runs and prints each trial's outcome, probes, time,
held, sensed normals and contact points, so two revisions' outcomes can be compared.
With `--against REV` the same measurement runs on that revision (`git archive` into a
temporary directory, or REV a directory holding the tree), alternating, and the ratios
are printed.

Usage:
  python bench/physics_compile.py [--objects cube concave_cube] [--run] [--against REV]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compile_time import measure_fresh, trees  # noqa: E402

SWEEP = "sweeps/quick-physics.toml"
PARTS = ("trace_s", "lower_s", "compile_s")


def measure(sweep_path: str, obj: str, run: bool) -> dict:
    """Trace, lower and compile (and with `run` run) one physics experiment's program."""
    import re

    import jax
    import numpy as np

    from hgjax.host import columns, program, runner
    from hgjax.host.sweep import expand, load_sweep
    from hgjax.names import OUTCOMES
    from hgjax.trial import rollout
    from scenes.scene import build_scene

    sweep = load_sweep(sweep_path)
    exp = next(e for e in sweep.experiments if e.coacd() is not None and tuple(e.objects) == (obj,))
    rows = expand(sweep)
    rows = rows[rows["experiment"] == exp.id].reset_index(drop=True)
    params = exp.params()
    device = jax.devices()[0]
    names = columns.controller_names(rows)
    model = program.make_model(
        [device], [build_scene(obj)], controllers=runner.laws_of(sweep, names), coacd=exp.coacd()
    )
    inputs = columns.trial_inputs(rows, len(rows), controllers=names)
    fn = jax.jit(rollout.batch)
    clocks = [(time.perf_counter(), time.process_time())]
    traced = fn.trace(model, params, inputs)
    clocks.append((time.perf_counter(), time.process_time()))
    lowered = traced.lower()
    clocks.append((time.perf_counter(), time.process_time()))
    compiled = lowered.compile()
    clocks.append((time.perf_counter(), time.process_time()))
    steps = list(zip(clocks, clocks[1:], strict=False))
    wall, cpu = ({p: b[i] - a[i] for p, (a, b) in zip(PARTS, steps, strict=True)} for i in (0, 1))
    text = lowered.as_text()
    out = {
        "object": obj,
        "pieces": int(model.physics.model.ngeom),
        **wall,
        "cpu": cpu,
        "trials": len(rows),
        "hlo_chars": len(text),
        "hlo_ops": len(re.findall(r"= stablehlo\.|^\s*stablehlo\.", text, re.M)),
        "while_loops": text.count("stablehlo.while"),
    }
    if run:
        t0 = time.perf_counter()
        res = jax.block_until_ready(compiled(model, params, inputs))
        out["run_s"] = time.perf_counter() - t0
        out["trials_out"] = [
            {
                "controller": c,
                "outcome": OUTCOMES[int(o)],
                "probes": int(p),
                "time_s": float(t),
                "held": None if res.held is None else bool(h),
                "n": np.asarray(n).round(5).tolist(),
                "x_mm": (1000 * np.asarray(x)).round(2).tolist(),
            }
            for c, o, p, t, h, n, x in zip(
                rows["controller"],
                res.outcome,
                res.n_probes,
                res.time_s,
                res.outcome if res.held is None else res.held,
                res.n,
                res.x,
                strict=True,
            )
        ]
    return out


def run_fresh(tree: Path, obj: str, run: bool) -> dict:
    """`measure` in a fresh process importing hgjax from `tree`, with an empty cache."""
    return measure_fresh(tree, __file__, [str(tree / SWEEP), obj] + (["--run"] if run else []))


def line(name: str, r: dict) -> str:
    total = sum(r[p] for p in PARTS)
    cpu = r["cpu"]
    text = (
        f"{name:<12} {r['object']:<13} trace {r['trace_s']:6.1f} s  lower {r['lower_s']:6.1f} s  "
        f"compile {r['compile_s']:6.1f} s  total {total:6.1f} s (CPU {sum(cpu.values()):6.1f} s)  "
        f"{r['hlo_chars'] / 1e6:.2f} M chars, {r['hlo_ops']} ops, {r['while_loops']} while"
    )
    if "run_s" in r:
        text += f"; ran {r['trials']} trials in {r['run_s']:.1f} s:"
        for t in r["trials_out"]:
            text += (
                f"\n    {t['controller']:<9} {t['outcome']:<20} probes {t['probes']:3d} "
                f"t {t['time_s']:8.4f} s held {t['held']}  n {t['n']}  x (mm) {t['x_mm']}"
            )
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["cube", "concave_cube"])
    ap.add_argument("--run", action="store_true", help="also run the trials, print outcomes")
    ap.add_argument("--against", metavar="REV", help="also measure this revision, alternating")
    ap.add_argument("--measure", nargs=2, metavar=("SWEEP", "OBJECT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(*args.measure, args.run)))
        return 0
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    with tempfile.TemporaryDirectory(prefix="hgjax-rev-") as tmp:
        runs: dict = {}
        for obj in args.objects:
            for name, tree in trees(args.against, Path(tmp)).items():
                r = run_fresh(tree, obj, args.run)
                runs[name, obj] = r
                print(line(name, r), flush=True)
    if args.against:
        for obj in args.objects:
            new, old = runs["this tree", obj], runs[args.against, obj]
            ratio = lambda k, new=new, old=old: new[k] / old[k]  # noqa: E731
            tot = sum(new[p] for p in PARTS) / sum(old[p] for p in PARTS)
            print(
                f"{obj}: this tree / {args.against}: lower {ratio('lower_s'):.2f}, compile "
                f"{ratio('compile_s'):.2f}, total {tot:.2f}, ops {ratio('hlo_ops'):.2f}"
            )
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
