"""The report as `hgjax run` writes it (its figures drawn in the picture workers the command
started before its trials) against `write_report` alone in one process, side by side.

In one process that has imported and run JAX first, as `hgjax run` has: the workers
(`picture_workers()`, one per core) started and waited for, then, on
fresh copies of RUN_DIR's inputs (`trials.parquet`, `run.json`, `sweep.toml`),
`write_report(run)` and `write_report(run, workers)` taking turns, `--repeat` rounds
after one of each to warm every cache. Prints each variant's median and rounds, the
ratio of the medians, the load average (1 min) before and after, and whether the two
wrote the same files, byte for byte.

Usage: python bench/report_workers.py RUN_DIR [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import jax
from report_parallel import fresh, medians, rounds  # bench/: v18's rounds, the same way

from hgjax.analysis.report import write_report
from hgjax.host.workers import picture_workers


def files(run: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(run.iterdir()) if p.is_file()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    jax.numpy.zeros(3).block_until_ready()
    load = os.getloadavg()[0]
    workers = picture_workers()
    if workers is None:
        raise SystemExit("bench/report_workers.py: one core, so hgjax run starts no workers")
    with workers:
        for _ in range(2 * workers.processes):  # every worker up and its imports done
            workers.submit(int).result()
        variants = {
            "write_report, one process": lambda run: write_report(run),
            f"figures in {workers.processes} workers": lambda run: write_report(run, workers),
        }
        written = {name: files(fn(fresh(args.run)).parent) for name, fn in variants.items()}
        times = rounds(variants, args.run, args.repeat)
    print(f"load average {load:.2f} before, {os.getloadavg()[0]:.2f} after; {os.cpu_count()} cores")
    serial, parallel = medians(times).values()
    print(f"ratio (workers / one process): {parallel / serial:.2f}")
    a, b = written.values()
    print(f"same files, byte for byte: {a == b} ({len(a)} files)")


if __name__ == "__main__":
    main()
