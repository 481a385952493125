"""`hgjax bench --quick` on this tree and on another revision, side by side.

Each run is a fresh process importing hgjax from its tree (`PYTHONPATH`), with an empty
persistent cache; with `--against REV` the two trees alternate, `--repeat` times, and
the ratio of the medians of each path's trials/s (compile excluded, as the bench counts
them) is printed, with each tree's ratio to its own run's serial reference.

Usage: python bench/throughput.py [--against REV|DIR] [--repeat 2] [-- BENCH ARGS]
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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compile_time import trees  # noqa: E402


def run_bench(tree: Path, extra: list[str]) -> dict:
    """One `hgjax bench` (default `--quick`) in a fresh process on `tree`: path → row."""
    with tempfile.TemporaryDirectory(prefix="hgjax-bench-") as tmp:
        out = Path(tmp) / "bench.json"
        env = dict(os.environ, PYTHONPATH=str(tree), HGJAX_CACHE=str(Path(tmp) / "cache"))
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        cmd = [sys.executable, "-m", "hgjax.cli", "bench", *(extra or ["--quick"])]
        done = subprocess.run(
            [*cmd, "--json", str(out)], env=env, cwd=tree, capture_output=True, text=True
        )
        if done.returncode != 0:
            sys.exit(f"throughput: the bench in {tree} failed:\n{done.stderr[-3000:]}")
        return {_path(p["path"]): p for p in json.loads(out.read_text())["paths"]}


def _path(name: str) -> str:
    """A row's path without the CPU's device count (which v20 added to its name: "hgjax,
    CPU (2 devices), one batch") or the pool's width ("50-lane pool"), so that the rows
    of two revisions meet; each run's line above names them in full."""
    return re.sub(r"\d+-lane pool", "lane pool", re.sub(r"CPU \(\d+ devices?\)", "CPU", name))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REV", help="also bench this revision, alternating")
    ap.add_argument("--repeat", type=int, default=1, help="fresh processes per tree")
    ap.add_argument("bench_args", nargs="*", help="hgjax bench's arguments (after --)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hgjax-rev-") as tmp:
        compared = trees(args.against, Path(tmp))
        runs: dict[str, list[dict]] = {name: [] for name in compared}
        for _ in range(args.repeat):
            for name, tree in compared.items():
                rows = run_bench(tree, args.bench_args)
                runs[name].append(rows)
                print(f"{name}: " + ", ".join(
                    f"{r['path']} {r['trials_per_s']:.1f}/s ({r['ratio_to_serial']:.1f}x serial, "
                    f"agree {r['agreement']:.0%})" for p, r in rows.items()
                ), flush=True)  # fmt: skip
    print()
    paths = list(runs["this tree"][0])
    med = {
        (name, p): {
            k: statistics.median(rs[p][k] for rs in runs[name] if p in rs)
            for k in ("trials_per_s", "ratio_to_serial")
        }
        for name in runs
        for p in paths
        if all(p in rs for rs in runs[name])
    }
    head = " ".join(f"{n:>22}" for n in runs) + ("  ratio" if args.against else "")
    print(f"{'path':<40} {head}")
    for p in paths:
        cells = [med.get((n, p)) for n in runs]
        text = " ".join(
            f"{c['trials_per_s']:>9.1f}/s ({c['ratio_to_serial']:>5.1f}x)" if c else f"{'-':>22}"
            for c in cells
        )
        ratio = ""
        if args.against and all(cells):
            ratio = f"  {cells[0]['trials_per_s'] / cells[1]['trials_per_s']:.2f}"
        print(f"{p:<40} {text}{ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
