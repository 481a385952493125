"""Where `write_report` spends its time: cProfile of one report of a run directory.

Usage: python bench/report_profile.py RUN_DIR [--top N] [--sort cumulative|tottime]

The run's inputs are copied to a temporary folder first (the run directory is only
read). The imports of the report are timed apart (wall clock) and left out of the
profile, which covers `write_report` alone; `HGJAX_PROFILE=1` adds its parts' split.
For the imports themselves use `python -X importtime -c "import hgjax.analysis.report"`.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import sys
import tempfile
import time
from pathlib import Path

INPUTS = ("trials.parquet", "run.json", "sweep.toml", "trials")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--top", type=int, default=40)
    p.add_argument("--sort", default="cumulative", choices=["cumulative", "tottime"])
    args = p.parse_args()
    os.environ.setdefault("HGJAX_PROFILE", "1")
    t = time.perf_counter()
    from hgjax import profile
    from hgjax.analysis.report import write_report

    imported = time.perf_counter() - t
    with tempfile.TemporaryDirectory(prefix="report_profile-") as tmp:
        run = Path(tmp) / "run"
        run.mkdir()
        for name in INPUTS:
            src = args.run / name
            if src.is_dir():
                shutil.copytree(src, run / name)
            elif src.is_file():
                shutil.copy2(src, run / name)
        prof = cProfile.Profile()
        t = time.perf_counter()
        prof.runcall(write_report, run)
        wall = time.perf_counter() - t
    print(f"import {imported:.3f} s, write_report {wall:.3f} s (under cProfile)", file=sys.stderr)
    print(profile.table(), file=sys.stderr)
    pstats.Stats(prof, stream=sys.stdout).sort_stats(args.sort).print_stats(args.top)


if __name__ == "__main__":
    main()
