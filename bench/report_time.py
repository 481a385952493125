"""How long `hgjax report RUN_DIR` takes, as a user sees it, at HEAD and at another revision.

Usage: python bench/report_time.py RUN_DIR [--against REV] [--repeats N]

REV defaults to c34d153, the last revision before PERFORMANCE.md's v12 (the report's
ANOVAs on their own design matrices, figures drawn again on kept figures).

Both revisions are exported with `git archive` into a temporary folder and run from
there (`PYTHONPATH` set to it), so the measure is of committed code, not of whatever the
working tree holds. Each run is a fresh `python -m hgjax.cli report` process on its own
copy of the run's inputs (`trials.parquet`, `run.json`, `sweep.toml`, the typical
trials' pictures), the two revisions taking turns, so that a machine whose load changes
slows both alike. The wall time is the whole process: interpreter start, imports, the
report; the CPU time (user + system) is that of the process and of the children it
waited for: worker processes that exit after it (a revision's forkserver pool) are left
out, so compare CPU times only between revisions that write the report in one process.
With `HGJAX_PROFILE=1` a revision that has `hgjax.profile` parts in its report prints
them; their medians are shown per revision.

Measure on a quiet machine, or read only the ratio: both sides share whatever else runs.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

INPUTS = ("trials.parquet", "run.json", "sweep.toml", "trials")
"""What `hgjax report` reads from a run directory; everything else it writes."""
PART = re.compile(r"^(?P<label>\s*\S.*?)\s+(?P<seconds>[0-9.]+) s$")


def export(rev: str, into: Path) -> Path:
    """The tree of `rev`, as `git archive` gives it, under `into/rev`."""
    tree = into / rev.replace("/", "_")
    tree.mkdir()
    archive = subprocess.run(["git", "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def short_names(revs: list[str]) -> dict[str, str]:
    """Each revision's short commit hash."""
    run = subprocess.check_output
    return {rev: run(["git", "rev-parse", "--short", rev], text=True).strip() for rev in revs}


def copy_inputs(run: Path, into: Path) -> Path:
    into.mkdir()
    for name in INPUTS:
        src = run / name
        if src.is_dir():
            shutil.copytree(src, into / name)
        elif src.is_file():
            shutil.copy2(src, into / name)
    return into


def time_report(tree: Path, run: Path) -> tuple[float, float, list[tuple[str, float]]]:
    """Wall and CPU seconds of one `hgjax report` process, and the profile parts it
    printed."""
    env = {**os.environ, "PYTHONPATH": str(tree), "HGJAX_PROFILE": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "hgjax.cli", "report", str(run)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if done.returncode:
        raise SystemExit(f"report_time: {tree.name}: hgjax report failed:\n{done.stderr}")
    parts = [
        (m["label"], float(m["seconds"]))
        for line in done.stderr.splitlines()
        if (m := PART.match(line))
    ]
    return wall, cpu, parts


def time_import(tree: Path) -> float:
    """CPU seconds of a process that only imports the report (`--imports`)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    code = "import hgjax.cli, hgjax.analysis.report"
    subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a finished run directory (it is only read)")
    p.add_argument("--against", default="c34d153", help="the other revision (default c34d153)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each revision (default 3)")
    p.add_argument(
        "--imports",
        action="store_true",
        help="also time, after each report, a process that only imports it, and print the "
        "report's CPU time less the imports' (on a loaded machine CPU time says more than "
        "wall time)",
    )
    args = p.parse_args()
    if not (args.run / "trials.parquet").is_file():
        raise SystemExit(f"report_time: {args.run}: no trials.parquet")
    revs = ["HEAD", args.against]
    names = short_names(revs)
    walls: dict[str, list[float]] = {rev: [] for rev in revs}
    cpus: dict[str, list[float]] = {rev: [] for rev in revs}
    parts: dict[str, dict[str, list[float]]] = {rev: {} for rev in revs}
    imports: dict[str, list[float]] = {rev: [] for rev in revs}
    with tempfile.TemporaryDirectory(prefix="report_time-") as tmp:
        trees = {rev: export(rev, Path(tmp)) for rev in revs}
        for i in range(args.repeats):
            for rev in revs:
                run = copy_inputs(args.run, Path(tmp) / f"run-{names[rev]}-{i}")
                wall, cpu, got = time_report(trees[rev], run)
                walls[rev].append(wall)
                cpus[rev].append(cpu)
                for label, seconds in got:
                    parts[rev].setdefault(label, []).append(seconds)
                extra = ""
                if args.imports:
                    imports[rev].append(time_import(trees[rev]))
                    extra = f", {imports[rev][-1]:.2f} s CPU importing alone"
                print(f"{rev} ({names[rev]}) run {i + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU"
                      f"{extra}", flush=True)  # fmt: skip
    print()
    for rev in revs:
        print(f"{rev} ({names[rev]}): median {statistics.median(walls[rev]):.2f} s wall "
              f"(of {', '.join(f'{w:.2f}' for w in walls[rev])}), "
              f"{statistics.median(cpus[rev]):.2f} s CPU")  # fmt: skip
        for label, seconds in parts[rev].items():
            print(f"  {label:<24} {statistics.median(seconds):7.3f} s")
        if args.imports:
            work = [c - m for c, m in zip(cpus[rev], imports[rev], strict=True)]
            print(f"  CPU less the imports' alone: median {statistics.median(work):.2f} s "
                  f"(of {', '.join(f'{w:.2f}' for w in work)})")  # fmt: skip
    ratio = statistics.median(walls[args.against]) / statistics.median(walls["HEAD"])
    print(f"{args.against} / HEAD, wall: {ratio:.2f}x")
    if args.imports:
        work = {r: statistics.median(c - m for c, m in zip(cpus[r], imports[r], strict=True))
                for r in revs}  # fmt: skip
        ratio = work[args.against] / work["HEAD"]
        print(f"{args.against} / HEAD, CPU less the imports': {ratio:.2f}x")


if __name__ == "__main__":
    main()
