"""How long the typical trials' pictures of a run take (`seeing.write_typical`, what
`hgjax run` draws between the trials and the report), at HEAD and at another revision.

Usage: python bench/pictures_time.py RUN_DIR [--against REV] [--repeats N] [--serial]

Both revisions are exported with `git archive` and run from there, each run a fresh
process on its own copy of the run's inputs, the revisions taking turns (as
`bench/report_time.py`). A process draws the pictures as `hgjax run` does: in two
picture workers (`host.workers.picture_workers`, started and warmed first, as the run
starts them before its trials), or with `--serial` one after another in the process
itself, where its CPU time is the whole cost. Printed per run: the wall time of
`write_typical` and, serially, the replays' and the figures' split. One untimed run of
each revision first fills the compile cache (`HGJAX_CACHE`, a temporary one), as the
run's own compile of the trial program would have, so the replays load their program.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from report_time import copy_inputs, export, short_names

PROCESS = r"""
import json, resource, sys, time
from hgjax.render import choose_gl
choose_gl()
from pathlib import Path
from hgjax import seeing
from hgjax.host.workers import picture_workers
run, serial = Path(sys.argv[1]), sys.argv[2] == "serial"
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
if serial:
    split = {}
    replay, draw = seeing.replay, seeing.draw_trial
    def timed(name, fn):
        def wrapped(*a, **k):
            t = time.perf_counter()
            out = fn(*a, **k)
            split[name] = split.get(name, 0.0) + time.perf_counter() - t
            return out
        return wrapped
    seeing.replay, seeing.draw_trial = timed("replay", replay), timed("figures", draw)
    t, c = time.perf_counter(), cpu()
    drawn = seeing.write_typical(run)
    print(json.dumps({"wall": time.perf_counter() - t, "cpu": cpu() - c, "n": len(drawn), **split}))
else:
    with picture_workers() as workers:
        workers.submit(int).result()  # up, as a run's workers are by its end
        t = time.perf_counter()
        drawn = seeing.write_typical(run, workers)
        print(json.dumps({"wall": time.perf_counter() - t, "n": len(drawn)}))
"""


def time_pictures(tree: Path, run: Path, serial: bool, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "HGJAX_CACHE": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", PROCESS, str(run), "serial" if serial else "workers"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode:
        raise SystemExit(f"pictures_time: {tree.name}: failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a finished run directory (it is only read)")
    p.add_argument("--against", default="76d475c", help="the other revision (default 76d475c)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each revision (default 3)")
    p.add_argument("--serial", action="store_true", help="draw in the process, no workers")
    args = p.parse_args()
    if not (args.run / "trials.parquet").is_file():
        raise SystemExit(f"pictures_time: {args.run}: no trials.parquet")
    revs = ["HEAD", args.against]
    names = short_names(revs)
    got: dict[str, list[dict]] = {rev: [] for rev in revs}
    how = "serially in the process" if args.serial else "in two picture workers"
    print(f"{args.run}: the typical trials' pictures, {how}; load {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="pictures_time-") as tmp:
        trees = {rev: export(rev, Path(tmp)) for rev in revs}
        cache = Path(tmp) / "cache"
        for rev in revs:  # untimed: the replays' program into the cache
            time_pictures(trees[rev], copy_inputs(args.run, Path(tmp) / f"warm-{rev}"), True, cache)
        for i in range(args.repeats):
            for rev in revs:
                run = copy_inputs(args.run, Path(tmp) / f"run-{names[rev]}-{i}")
                r = time_pictures(trees[rev], run, args.serial, cache)
                got[rev].append(r)
                keys = [k for k in ("cpu", "replay", "figures") if k in r]
                split = "".join(f", {k} {r[k]:.2f} s" for k in keys)
                print(f"{rev} ({names[rev]}) run {i + 1}: {r['n']} pictures, {r['wall']:.2f} s wall"
                      f"{split}", flush=True)  # fmt: skip
    print()
    med = {rev: {k: statistics.median(r[k] for r in got[rev]) for k in got[rev][0]} for rev in revs}
    for rev in revs:
        parts = ", ".join(f"{k} {v:.2f} s" for k, v in med[rev].items() if k != "n")
        print(f"{rev} ({names[rev]}): median {parts}")
    for key in ("wall", "cpu", "figures"):
        if key in med["HEAD"]:
            ratio = med[args.against][key] / med["HEAD"][key]
            print(f"{args.against} / HEAD, {key}: {ratio:.2f}x")
    print(f"load {os.getloadavg()}")


if __name__ == "__main__":
    main()
