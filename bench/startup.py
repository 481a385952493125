"""A run's start, cold and warm: `hgjax run SWEEP --profile` in fresh processes, the first
with an empty cache, the second with the cache the first filled, side by side; with
`--against REV`, the same two runs of that revision beside them, with a cache of its
own, and the ratio of the warm starts. Both are committed code, HEAD and REV, exported by
`git archive` (an edit of the work tree during a run would change the warm start's key).

Prints each run's split (`hgjax run --profile`: import, sweep, mesh build, trace, lower,
XLA compile, trials, pictures, report), for HEAD's warm run also how much of
each part came before its first trial, and when the first trial started: seconds after
hgjax's import (about the process's start) and after the imports. The wall is measured
from outside, from the process's spawn to its exit; the load average (1 min) is read
before each run. Then checks that the cold and the warm run wrote the same
trials.parquet, byte for byte (and, with --against, that both revisions did).

A revision before the profile went to stderr printed it on stdout: both are read.

With `--repeat N`, each side's warm run is made N times (the sides taking turns, into
fresh run directories) and the medians shown, with every warm run's first trial.

Usage: python bench/startup.py SWEEP [--against REV] [--repeat N] [hgjax run flags]
(e.g. sweeps/quick.toml --no-report for a quick check, sweeps/paper.toml --no-pictures
for the headline).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROW = re.compile(
    r"^(?P<indent>\s*)(?P<name>\S.*?)\s+(?P<all>-?[\d.]+) s(?:\s+(?P<before>[\d.]+) s)?$"
)
HERE = Path(__file__).resolve().parents[1]


def run(tree: Path, sweep: str, out: Path, cache: Path, flags: list[str]) -> dict:
    """One `hgjax run --profile` of the code in `tree`, in a fresh process: its parts
    (name -> seconds), the parts before the first trial (name -> seconds, where it says),
    its wall, and the load average before it."""
    cmd = [sys.executable, "-m", "hgjax.cli", "run", sweep, "--out", str(out), "--profile"]
    env = {**os.environ, "HGJAX_CACHE": str(cache), "PYTHONPATH": str(tree)}
    load = os.getloadavg()[0]
    t = time.perf_counter()
    done = subprocess.run(
        [*cmd, "--no-progress", *flags], capture_output=True, text=True, env=env, cwd=tree
    )
    wall = time.perf_counter() - t
    if done.returncode != 0:
        sys.exit(f"startup: {' '.join(cmd)} in {tree} failed:\n{done.stderr[-2000:]}")
    parts, before = {}, {}
    for line in (done.stdout + "\n" + done.stderr).splitlines():
        if m := ROW.match(line):
            name = ("  " if m["indent"] else "") + m["name"]
            parts[name] = float(m["all"])
            if m["before"] is not None:
                before[name] = float(m["before"])
    return {"parts": parts, "before": before, "wall": wall, "load": load, "out": out}


def export(rev: str, into: Path) -> Path:
    """The tree of `rev`, as `git archive` gives it, under `into`."""
    into.mkdir()
    archive = subprocess.run(
        ["git", "archive", rev], check=True, capture_output=True, cwd=HERE
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sweep")
    p.add_argument("--against", metavar="REV", help="also cold and warm runs of this revision")
    p.add_argument(
        "--repeat", type=int, default=1, help="warm runs per side, taking turns (medians shown)"
    )
    args, flags = p.parse_known_args(argv)
    sweep = str(Path(args.sweep).resolve())
    runs = {}
    with tempfile.TemporaryDirectory(prefix="hgjax-startup-") as tmp:
        root = Path(tmp)
        sides = [("", export("HEAD", root / "head"))]  # committed code, not the work tree's
        if args.against:
            sides.insert(0, (f"{args.against} ", export(args.against, root / "rev")))
        caches = {label: root / f"cache-{i}" for i, (label, _) in enumerate(sides)}
        for label, tree in sides:
            name = f"{label}cold"
            runs[name] = run(tree, sweep, root / name.replace(" ", "-"), caches[label], flags)
        warm = {label: [] for label, _ in sides}
        for i in range(args.repeat):  # the sides taking turns
            for label, tree in sides:
                out = root / f"{label}warm-{i}".replace(" ", "-")
                warm[label].append(run(tree, sweep, out, caches[label], flags))
        for label, _ in sides:
            runs[f"{label}warm"] = _median(warm[label])
        same = {
            name: (runs[name]["out"] / "trials.parquet").read_bytes()
            == (runs["cold"]["out"] / "trials.parquet").read_bytes()
            for name in runs
            if name != "cold"
        }
    print(f"{args.sweep} {' '.join(flags)}: cold (empty cache) and warm (filled), fresh processes")
    if args.repeat > 1:
        print(f"warm: the median of {args.repeat} runs a side, the sides taking turns")
    names = list(runs)
    head = "".join(f"{n:>14}" for n in names)
    print(f"{'part':<22}{head}{'warm, before':>14}{'warm/cold':>10}", end="")
    print(f"{'warm/' + args.against + ' warm':>22}" if args.against else "")
    parts = dict.fromkeys(p for r in runs.values() for p in r["parts"])
    for part in parts:
        cells = "".join(_s(r["parts"].get(part)) for r in runs.values())
        line = f"{part:<22}{cells}{_s(runs['warm']['before'].get(part))}"
        line += _ratio(runs["warm"]["parts"].get(part), runs["cold"]["parts"].get(part), 10)
        if args.against:
            other = runs[f"{args.against} warm"]["parts"].get(part)
            line += _ratio(runs["warm"]["parts"].get(part), other, 22)
        print(line)
    for label, key in (("wall (outside)", "wall"), ("load average before", "load")):
        cells = "".join(_s(r[key]) for r in runs.values())
        line = f"{label:<22}{cells}{'':>14}"
        if key == "wall":
            line += _ratio(runs["warm"]["wall"], runs["cold"]["wall"], 10)
            if args.against:
                line += _ratio(runs["warm"]["wall"], runs[f"{args.against} warm"]["wall"], 22)
        print(line)
    for name, r in runs.items():
        first = r["parts"].get("first trial at")
        if first is not None:
            before = r["before"].get("import", r["parts"].get("import", 0.0))
            print(
                f"{name}: first trial {first:.3f} s after hgjax's import, "
                f"{first - before:.3f} s after the imports before it"
            )
    for name, r in runs.items():
        if len(r.get("firsts", [])) > 1:
            print(f"{name}: first trials at " + ", ".join(f"{x:.3f}" for x in r["firsts"]) + " s")
    for name, ok in same.items():
        print(f"trials.parquet of {name} byte-identical to cold's: {ok}")
    return 0 if all(same.values()) else 1


def _median(runs: list[dict]) -> dict:
    """One run's dict of several: each part's, the wall's and the load's median, the
    first run's table to compare, and every run's first trial (`firsts`)."""

    def med(field: str) -> dict:
        names = dict.fromkeys(k for r in runs for k in r[field])
        return {k: statistics.median(r[field][k] for r in runs if k in r[field]) for k in names}

    return {
        "parts": med("parts"),
        "before": med("before"),
        "wall": statistics.median(r["wall"] for r in runs),
        "load": statistics.median(r["load"] for r in runs),
        "out": runs[0]["out"],
        "firsts": [r["parts"].get("first trial at") for r in runs],
    }


def _s(x: float | None) -> str:
    return f"{'-':>14}" if x is None else f"{x:14.3f}"


def _ratio(a: float | None, b: float | None, width: int) -> str:
    return f"{a / b:{width}.3f}" if a is not None and b else f"{'':>{width}}"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
