"""The floor under a warm start: what fresh Python processes take to import what any run
needs before its first trial, before hgjax does anything.

Each line is a fresh process running one statement, `--repeats` times, the lines taking
turns; printed: the median wall (spawn to exit, from outside) and CPU time (user +
system), and the load average (1 min) before and after. `import jax` brings NumPy and
ml_dtypes; `hgjax.host.warm` is all a warm start imports before it dispatches.

Usage: python bench/import_floor.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STATEMENTS = {
    "python": "pass",
    "numpy": "import numpy",
    "ml_dtypes": "import ml_dtypes",
    "jax": "import jax",
    "jax + devices": "import jax; jax.local_devices()",
    "hgjax.host.warm": "import hgjax.host.warm, jax; jax.local_devices()",
}


def once(statement: str) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", statement],
        check=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        cwd=ROOT,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    load = os.getloadavg()[0]
    times = {name: [] for name in STATEMENTS}
    for _ in range(args.repeats):
        for name, statement in STATEMENTS.items():
            times[name].append(once(statement))
    print(f"fresh processes, median of {args.repeats}; load average {load:.2f} before, ", end="")
    print(f"{os.getloadavg()[0]:.2f} after")
    print(f"{'':<18}{'wall s':>9}{'cpu s':>9}")
    for name, runs in times.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        print(f"{name:<18}{wall:9.3f}{cpu:9.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
