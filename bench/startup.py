"""A run's start, cold and warm: `hgjax run SWEEP --profile` in two fresh processes, the
first with an empty cache, the second with the cache the first filled, side by side.

Prints each run's split (`hgjax run --profile`: import, sweep, mesh build, trace, lower,
XLA compile, trials, pictures, report), the warm run's share of each part, and when the
first trial started: seconds after hgjax's import (about the process's start) and after
the imports. Then checks that both runs wrote the same trials.parquet, byte for byte.
The wall column is measured from outside, from the process's spawn to its exit.

Usage: python bench/startup.py SWEEP [hgjax run flags, e.g. --no-report --no-pictures]
(sweeps/quick.toml for a quick check, sweeps/paper.toml for the headline).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROW = re.compile(r"^(\s*)(.+?)\s+(-?[\d.]+) s$")


def run(sweep: str, out: Path, cache: Path, flags: list[str]) -> tuple[dict, float]:
    """One `hgjax run --profile` in a fresh process: its parts (name -> s) and its wall."""
    cmd = [sys.executable, "-m", "hgjax.cli", "run", sweep, "--out", str(out), "--profile"]
    env = {**os.environ, "HGJAX_CACHE": str(cache)}
    t = time.perf_counter()
    done = subprocess.run([*cmd, "--no-progress", *flags], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        sys.exit(f"startup: {' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    parts = {}
    for line in done.stdout.splitlines():
        if m := ROW.match(line):
            parts[("  " if m[1] else "") + m[2]] = float(m[3])
    return parts, wall


def main(argv: list[str]) -> int:
    if not argv:
        sys.exit(__doc__)
    sweep, flags = argv[0], argv[1:]
    with tempfile.TemporaryDirectory(prefix="hgjax-startup-") as tmp:
        root = Path(tmp)
        cold, cold_wall = run(sweep, root / "cold", root / "cache", flags)
        warm, warm_wall = run(sweep, root / "warm", root / "cache", flags)
        same = (root / "cold/trials.parquet").read_bytes() == (
            root / "warm/trials.parquet"
        ).read_bytes()
    print(f"{sweep} {' '.join(flags)}: cold (empty cache) and warm (filled), fresh processes")
    print(f"{'part':<22} {'cold s':>9} {'warm s':>9} {'warm/cold':>10}")
    for name in dict.fromkeys([*cold, *warm]):
        a, b = cold.get(name), warm.get(name)
        ratio = f"{b / a:10.3f}" if a and b is not None else f"{'':>10}"
        print(f"{name:<22} {_s(a)} {_s(b)} {ratio}")
    print(f"{'wall (outside)':<22} {cold_wall:9.3f} {warm_wall:9.3f} {warm_wall / cold_wall:10.3f}")
    for label, p in (("cold", cold), ("warm", warm)):
        first = p.get("first trial at")
        if first is not None:
            print(
                f"{label}: first trial {first:.3f} s after hgjax's import, "
                f"{first - p.get('import', 0.0):.3f} s after the imports"
            )
    print(f"trials.parquet byte-identical: {same}")
    return 0 if same else 1


def _s(x: float | None) -> str:
    return f"{'-':>9}" if x is None else f"{x:9.3f}"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
