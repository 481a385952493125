"""The report's figures beside its statistics, tried two ways, against `write_report`.

In one process, on copies of RUN_DIR's inputs (`trials.parquet`, `run.json`,
`sweep.toml`), after one `write_report` to warm every cache: `write_report` itself (one
job after another), then its statistics with the figures drawn at once in a thread, and
with the first N figures drawn in a child made by `os.fork` (no start, no second set of
imports; JAX imported and run first, as in `hgjax run`) while the parent draws the rest.
The parallel variants leave out the markdown and the JSON files (about 0.1 s), so they
are measured a little short. Also: the figures alone in this process and in a forked
child, to see what drawing in a child costs. Medians of `--repeat` rounds, the variants
taking turns.

Usage: python bench/report_parallel.py RUN_DIR [--repeat 3] [--split 10 12]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax

from hgjax.analysis import report
from hgjax.analysis.figures import draw, figure_jobs

INPUTS = ("trials.parquet", "run.json", "sweep.toml")


def fresh(src: Path) -> Path:
    d = Path(tempfile.mkdtemp(prefix="hgjax-report-"))
    for name in INPUTS:
        if (src / name).exists():
            shutil.copy(src / name, d / name)
    return d


def rounds(variants: dict, src: Path, repeat: int) -> dict[str, list[float]]:
    """Each variant (a function of a run directory) timed on fresh copies of `src`'s
    inputs, `repeat` rounds, the variants taking turns: the seconds of each."""
    times = {name: [] for name in variants}
    for _ in range(repeat):
        for name, fn in variants.items():
            run = fresh(src)
            t = time.perf_counter()
            fn(run)
            times[name].append(time.perf_counter() - t)
            shutil.rmtree(run, ignore_errors=True)
    return times


def medians(times: dict[str, list[float]]) -> dict[str, float]:
    """Print each variant's median and rounds; returns the medians."""
    out = {}
    for name, ts in times.items():
        out[name] = statistics.median(ts)
        print(f"{name:<28} median {out[name]:.3f} s  ({', '.join(f'{t:.3f}' for t in ts)})")
    return out


def _statistics(df) -> None:
    with report.threadpool_limits(report.ONE_THREAD):
        {e: report.experiment_stats(g) for e, g in report.by_experiment(df).items()}
        report.study_rows(df)
        report.summary_table(df)


def _figures(jobs) -> None:
    kept = {}
    for job in jobs:
        draw(*job, kept)


def threaded(run: Path) -> None:
    df = report.load_trials(run)
    with ThreadPoolExecutor(1) as pool:
        figures = pool.submit(_figures, figure_jobs(df, run))
        _statistics(df)
        figures.result()


def _fork(work) -> int:
    with warnings.catch_warnings():  # JAX warns of forking its threads; the child uses none
        warnings.simplefilter("ignore")
        pid = os.fork()
    if pid == 0:
        try:
            work()
        finally:
            os._exit(0)
    return pid


def forked(run: Path, split: int) -> None:
    df = report.load_trials(run)
    jobs = figure_jobs(df, run)
    pid = _fork(lambda: _figures(jobs[:split]))
    _statistics(df)
    _figures(jobs[split:])
    os.waitpid(pid, 0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--split", type=int, nargs="+", default=[10, 12])
    args = p.parse_args()
    jax.numpy.zeros(3).block_until_ready()
    report.write_report(fresh(args.run))
    variants = {"write_report": report.write_report, "figures in a thread": threaded}
    for n in args.split:
        variants[f"first {n} figures forked"] = lambda run, n=n: forked(run, n)
    times = rounds(variants, args.run, args.repeat)
    print(f"load {os.getloadavg()}")
    medians(times)
    run = fresh(args.run)
    jobs = figure_jobs(report.load_trials(run), run)
    t = time.perf_counter()
    _figures(jobs)
    alone = time.perf_counter() - t
    t = time.perf_counter()
    os.waitpid(_fork(lambda: _figures(jobs)), 0)
    child = time.perf_counter() - t
    print(f"all figures: in this process {alone:.3f} s, in a forked child {child:.3f} s")


if __name__ == "__main__":
    main()
