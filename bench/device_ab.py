"""The bench's lane pool and one batch on this machine's first device, this tree against
another, side by side (e.g. on a GPU machine, where the bench's CPU references would
only cost device time).

Each measurement is a fresh process importing hgjax from its tree, with an empty
persistent cache (`compile_time.measure_fresh`), on `jax.devices()[0]`: the study's
concave-cube trials (`hgjax.bench`) on the lane pool the bench gives them, with each
cast, then as one batch, each compiled, warmed and timed (`bench.run_hgjax`). The trees
take turns `--repeat` times; the medians' ratios and whether both trees ended every
trial alike are printed last.

Usage: python bench/device_ab.py OTHER_TREE [--trials 2800] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compile_time  # noqa: E402

HERE = compile_time.ROOT


def measure(trials: int) -> dict:
    import jax

    from hgjax import bench

    rows = bench.concave_cube_trials(trials)
    device = jax.devices()[0]
    wide, narrow = (bench.pool_lanes([device], len(rows), c) for c in (True, False))
    out = {}
    for name, kw in (
        (f"{wide}-lane pool, clustered cast", {"lanes": wide, "clusters": True}),
        (f"{narrow}-lane pool, brute-force cast", {"lanes": narrow, "clusters": False}),
        ("one batch", {}),
    ):
        table, wall, compile_s, _ = bench.run_hgjax(rows, [device], **kw)
        out[name] = {
            "trials_per_s": len(rows) / wall,
            "compile_s": compile_s,
            "outcomes": table["outcome"].tolist(),
        }
    return {"device": device.device_kind, "paths": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path)
    ap.add_argument("--trials", type=int, default=2800)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(args.trials)))
        return
    trees = {"this tree": HERE, str(args.other): args.other.resolve()}
    got: dict[str, list[dict]] = {name: [] for name in trees}
    for _ in range(args.repeat):
        for name, tree in trees.items():
            r = compile_time.measure_fresh(
                tree, __file__, ["--trials", str(args.trials), str(tree)]
            )
            got[name].append(r)
            rates = ", ".join(
                f"{p} {v['trials_per_s']:.0f}/s (compile {v['compile_s']:.1f} s)"
                for p, v in r["paths"].items()
            )
            print(f"{name} on {r['device']}: {rates}", flush=True)
    print()
    (this, other) = trees
    for path in got[this][0]["paths"]:
        med = {
            n: {
                k: statistics.median(r["paths"][path][k] for r in got[n])
                for k in ("trials_per_s", "compile_s")
            }
            for n in trees
        }
        same = got[this][0]["paths"][path]["outcomes"] == got[other][0]["paths"][path]["outcomes"]
        a, b = med[this], med[other]
        ratio = a["trials_per_s"] / b["trials_per_s"]
        print(
            f"{path:<36} trials/s {a['trials_per_s']:8.0f} / {b['trials_per_s']:8.0f}"
            f" ({ratio:.2f}x)  compile {a['compile_s']:5.1f} / {b['compile_s']:5.1f} s"
            f"  outcomes alike: {same}"
        )


if __name__ == "__main__":
    main()
