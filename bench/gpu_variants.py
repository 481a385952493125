"""The study's trials on this machine's first device (a GPU) under variants of the lane
pool's width, the cast and XLA's flags, side by side: the lever for `hgjax bench
--study`'s GPU ratio.

A variant is 'NAME LANES CAST [XLA_FLAG ...]' (CAST: clustered or brute). Each runs in a
fresh process importing hgjax from this tree, with an empty persistent cache: every
trial of the study (`bench.study_trials`) through `bench.run_hgjax` (the runner's
program, compiled, warmed by one call, then timed over all the trials), on `LANES`
lanes. The variants take turns `--repeat` times; the medians, their ratio to the
first variant and whether each ended every trial as the first did are printed last. A
variant whose process fails (an XLA flag this jaxlib does not know) is reported, not
fatal.

Usage: python bench/gpu_variants.py [--repeat 2] [--trials N] VARIANT ...
  e.g. python bench/gpu_variants.py 'base 3700 brute' 'clustered 3700 clustered' \
         'graphs 3700 brute --xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL'
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measure(lanes: int, cast: str, trials: int | None) -> dict:
    import jax

    from hgjax import bench

    rows = bench.study_trials(trials)
    device = jax.devices()[0]
    table, wall, compile_s, peak = bench.run_hgjax(
        rows, [device], lanes=lanes, clusters=cast == "clustered"
    )
    pairs = zip(table["outcome"], table["n_probes"], strict=True)
    outcomes = "".join(f"{o}:{n};" for o, n in pairs)
    return {
        "device": device.device_kind,
        "trials": len(rows),
        "trials_per_s": len(rows) / wall,
        "compile_s": compile_s,
        "peak_mib": peak,
        "outcomes": hashlib.sha256(outcomes.encode()).hexdigest()[:16],
    }


def run(spec: str, trials: int | None) -> dict | str:
    """One variant in a fresh process: its measurement, or the last line of its error."""
    _, lanes, cast, *flags = spec.split()
    with tempfile.TemporaryDirectory(prefix="hgjax-variant-cache-") as cache:
        path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
        env = dict(os.environ, PYTHONPATH=path, HGJAX_CACHE=cache)
        env["XLA_FLAGS"] = " ".join([os.environ.get("XLA_FLAGS", ""), *flags]).strip()
        args = [sys.executable, __file__, "--measure", lanes, cast]
        args += ["--trials", str(trials)] if trials else []
        out = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        tail = [line for line in out.stderr.strip().splitlines() if line.strip()]
        return (tail or [f"exit {out.returncode}"])[-1][:200]
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--trials", type=int, default=None, help="evenly spread; default all")
    ap.add_argument("--measure", nargs=2, metavar=("LANES", "CAST"), help=argparse.SUPPRESS)
    ap.add_argument("variants", nargs="*")
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(int(args.measure[0]), args.measure[1], args.trials)))
        return
    if not args.variants:
        sys.exit("gpu_variants: name at least one variant 'NAME LANES CAST [XLA_FLAG ...]'")
    for spec in args.variants:
        parts = spec.split()
        if len(parts) < 3 or not parts[1].isdigit() or parts[2] not in ("clustered", "brute"):
            sys.exit(f"gpu_variants: {spec!r} is not 'NAME LANES clustered|brute [FLAG ...]'")
    got: dict[str, list] = {spec: [] for spec in args.variants}
    for _ in range(args.repeat):
        for spec in args.variants:
            r = run(spec, args.trials)
            got[spec].append(r)
            text = (
                r
                if isinstance(r, str)
                else (
                    f"{r['trials_per_s']:8.0f} trials/s, compile {r['compile_s']:.1f} s on "
                    f"{r['device']} ({r['trials']} trials, outcomes {r['outcomes']})"
                )
            )
            print(f"{spec}: {text}", flush=True)
    print()
    base = None
    for spec, runs in got.items():
        ok = [r for r in runs if not isinstance(r, str)]
        name = spec.split()[0]
        if not ok:
            print(f"{name:<16} failed: {runs[0]}")
            continue
        rate = statistics.median(r["trials_per_s"] for r in ok)
        comp = statistics.median(r["compile_s"] for r in ok)
        base = base or (rate, comp, ok[0]["outcomes"])
        same = all(r["outcomes"] == base[2] for r in ok)
        print(
            f"{name:<16} {rate:8.0f} trials/s ({rate / base[0]:.2f}x)  compile {comp:5.1f} s"
            f" ({comp / base[1]:.2f}x)  outcomes as the first: {same}   [{spec}]"
        )


if __name__ == "__main__":
    main()
