"""The floor under a warm start: what fresh Python processes take to import what any run
needs before its first trial, before hgjax does anything.

Each line is a fresh process running one statement, `--repeats` times, the lines taking
turns; printed: the median wall (spawn to exit, from outside) and CPU time (user +
system), and the load average (1 min) before and after. `import jax` brings NumPy and
ml_dtypes; `hgjax.host.warm` is all a warm start imports before it dispatches; the last line,
what `hgjax run` imports before its first chunk when it starts cold.

With `--beside DIR`, every statement also runs with DIR before the project on the path
(say `pip install --no-deps --target DIR ml_dtypes==0.7.0`, the version hgjax's
dependencies now exclude), the two taking turns, side by side with the ratio.

Usage: python bench/import_floor.py [--repeats N] [--beside DIR]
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
    "hgjax run's modules": "import hgjax.host.warm, hgjax.host.sweep, hgjax.host.runner",
}


def once(statement: str, path: str) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(  # -P: the path is PYTHONPATH's alone, not the working directory first
        [sys.executable, "-P", "-c", statement],
        check=True,
        env={**os.environ, "PYTHONPATH": path},
        cwd=ROOT,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--beside", metavar="DIR", help="also with DIR first on the path")
    args = p.parse_args(argv)
    paths = {"": str(ROOT)}
    if args.beside:
        beside = Path(args.beside).resolve()
        paths[f"with {args.beside}"] = os.pathsep.join([str(beside), str(ROOT)])
    load = os.getloadavg()[0]
    times = {(name, side): [] for name in STATEMENTS for side in paths}
    for _ in range(args.repeats):
        for name, statement in STATEMENTS.items():
            for side, path in paths.items():
                times[name, side].append(once(statement, path))
    print(f"fresh processes, median of {args.repeats}; load average {load:.2f} before, ", end="")
    print(f"{os.getloadavg()[0]:.2f} after")
    head = "".join(f"{'wall s':>9}{'cpu s':>9}" for _ in paths)
    sides = "".join(f" {side or 'as installed':>17}" for side in paths)
    print(f"{'':<18}{sides}" + (f"{'wall ratio':>12}" if args.beside else ""))
    print(f"{'':<18}{head}")
    for name in STATEMENTS:
        line, walls = f"{name:<18}", []
        for side in paths:
            runs = times[name, side]
            walls.append(statistics.median(w for w, _ in runs))
            line += f"{walls[-1]:9.3f}{statistics.median(c for _, c in runs):9.3f}"
        if args.beside:
            line += f"{walls[1] / walls[0]:12.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
