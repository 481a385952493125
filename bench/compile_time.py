"""How long the study's program takes to compile, cold: trace, lower and XLA compile apart.

The program is the one `hgjax run SWEEP` compiles (default `sweeps/paper.toml`): the
sweep's objects in one stack, its first chunk's shapes, the lane pool the runner would
pick on this machine (`hgjax.host.runner.run_sweep`). Each measurement runs in a fresh
process with no persistent compilation cache, so nothing is reused from a run before.
With `--against REV` the same measurement runs on that revision too (`git archive` into
a temporary directory; or REV is a directory holding that tree, e.g. on a machine without
the repository's history), alternating the two, and the ratio of the medians is printed.
The lowered program's size (StableHLO characters, ops, while loops, conditionals) is
printed beside the times: compile time follows the program's size. Each time is given
as wall-clock and as the process's CPU time: on a shared machine the second is the
steadier of the two.

Usage:
  python bench/compile_time.py [--sweep sweeps/paper.toml] [--repeat 3] [--against REV|DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import sweep_program

ROOT = Path(__file__).resolve().parent.parent
PARTS = ("trace_s", "lower_s", "compile_s")


def measure(sweep_path: str) -> dict:
    """Trace, lower and compile the sweep's program in this process (the runner's steps)."""
    t_import = time.perf_counter()
    try:  # the CPU devices the command would have (a revision before v20 had one)
        from hgjax.host import cores

        cores.every_core()
    except ImportError:
        pass
    import jax

    from hgjax.host.sweep import load_sweep

    import_s = time.perf_counter() - t_import
    devices = jax.local_devices()
    built = sweep_program.build(load_sweep(sweep_path), devices=devices)
    first = sweep_program.first_chunk(built, devices)
    clocks = [(time.perf_counter(), time.process_time())]
    traced = first.fn.trace(*first.args)
    clocks.append((time.perf_counter(), time.process_time()))
    lowered = traced.lower()
    clocks.append((time.perf_counter(), time.process_time()))
    lowered.compile()
    clocks.append((time.perf_counter(), time.process_time()))
    steps = list(zip(clocks, clocks[1:], strict=False))
    wall, cpu = ({p: b[i] - a[i] for p, (a, b) in zip(PARTS, steps, strict=True)} for i in (0, 1))
    text = lowered.as_text()
    return {
        "import_s": import_s,
        **wall,
        "cpu": cpu,
        "batch": first.size,
        "lanes": first.lanes,
        "device": f"{len(devices)} x {devices[0].device_kind}",
        "hlo_chars": len(text),
        "hlo_ops": len(re.findall(r"= stablehlo\.|^\s*stablehlo\.", text, re.M)),
        "while_loops": text.count("stablehlo.while"),
        "conditionals": text.count("stablehlo.case") + text.count("stablehlo.if"),
        "functions": text.count("func.func"),
    }


def run_fresh(tree: Path, sweep: str) -> dict:
    """`measure` in a fresh process importing hgjax from `tree`, with an empty cache."""
    return measure_fresh(tree, __file__, [str(tree / sweep)])


def measure_fresh(tree: Path, script: str, args: list[str]) -> dict:
    """`script --measure ARGS` in a fresh process importing hgjax from `tree`, with an
    empty persistent cache: the JSON of its last line. `tree` goes before any
    `PYTHONPATH` already set, so that wheels installed there (a GPU machine's,
    `gpu_setup.sh`) stay importable."""
    with tempfile.TemporaryDirectory(prefix="hgjax-measure-cache-") as cache:
        path = os.pathsep.join(p for p in (str(tree), os.environ.get("PYTHONPATH")) if p)
        env = dict(os.environ, PYTHONPATH=path, HGJAX_CACHE=cache)
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        out = subprocess.run(
            [sys.executable, script, "--measure", *args],
            env=env,
            cwd=tree,
            capture_output=True,
            text=True,
            check=False,
        )
    if out.returncode != 0:
        name = Path(script).stem
        sys.exit(f"{name}: the measurement in {tree} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def export(rev: str, into: Path) -> Path:
    """The tree of revision `rev` of this repository, written under `into`."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=False
    )
    if archive.returncode != 0:
        script = Path(sys.argv[0]).stem
        sys.exit(f"{script}: no revision {rev!r}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def trees(against: str | None, tmp: Path) -> dict[str, Path]:
    """{name: tree}: this checkout, and with `against` that revision exported under
    `tmp` (or that directory, if it is one)."""
    found = {"this tree": ROOT}
    if against:
        given = Path(against)
        found[against] = given if given.is_dir() else export(against, tmp)
    return found


def line(name: str, r: dict) -> str:
    total, cpu = sum(r[p] for p in PARTS), r["cpu"]
    return (
        f"{name:<12} trace {r['trace_s']:5.2f} s  lower {r['lower_s']:5.2f} s  "
        f"XLA compile {r['compile_s']:5.2f} s  total {total:5.2f} s (CPU time: "
        f"{cpu['trace_s']:.2f} / {cpu['lower_s']:.2f} / {cpu['compile_s']:.2f} s)  "
        f"({r['hlo_chars'] / 1e6:.2f} M chars, {r['hlo_ops']} ops, {r['while_loops']} while, "
        f"{r['conditionals']} cond)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="sweeps/paper.toml", help="relative to each tree")
    ap.add_argument("--repeat", type=int, default=1, help="fresh processes per tree")
    ap.add_argument("--against", metavar="REV", help="also measure this revision, alternating")
    ap.add_argument("--measure", metavar="SWEEP", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure)))
        return 0
    with tempfile.TemporaryDirectory(prefix="hgjax-rev-") as tmp:
        compared = trees(args.against, Path(tmp))
        runs: dict[str, list[dict]] = {name: [] for name in compared}
        for _ in range(args.repeat):
            for name, tree in compared.items():
                r = run_fresh(tree, args.sweep)
                runs[name].append(r)
                print(line(name, r), flush=True)
    first = runs["this tree"][0]
    print(f"\n{args.sweep}: batch {first['batch']}, lanes {first['lanes']}, {first['device']}")
    medians = {}
    for name, rs in runs.items():
        for clock, pick in (("wall", lambda r, p: r[p]), ("CPU", lambda r, p: r["cpu"][p])):
            m = {p: statistics.median(pick(r, p) for r in rs) for p in PARTS}
            medians[name, clock] = m
            print(
                f"median of {len(rs)}, {name:<12} {clock:<4} trace {m['trace_s']:.2f} s, lower "
                f"{m['lower_s']:.2f} s, XLA compile {m['compile_s']:.2f} s, "
                f"total {sum(m.values()):.2f} s"
            )
    if args.against:
        for clock in ("wall", "CPU"):
            new, old = medians["this tree", clock], medians[args.against, clock]
            ratios = ", ".join(f"{p[:-2]} {new[p] / old[p]:.2f}" for p in PARTS)
            total = sum(new.values()) / sum(old.values())
            print(f"this tree / {args.against} ({clock} time): {ratios}, total {total:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
