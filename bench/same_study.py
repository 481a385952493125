"""Do two runs of a sweep end alike? Their trials.parquet compared trial by trial.

Prints how many trials changed outcome class (and from which to which), how many
changed success, how many probes or times differ, and the largest difference of the
final contacts; lists the first trials that moved. Exit status 1 if any class changed.

Usage: python bench/same_study.py RUN_A RUN_B [--show 10]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

KEYS = ["experiment", "trial_id"]
CONTACTS = [f"contact_{f}_{a}" for f in "rl" for a in "xyz"]


def load(run: str) -> pd.DataFrame:
    path = Path(run)
    path = path / "trials.parquet" if path.is_dir() else path
    return pd.read_parquet(path).set_index(KEYS).sort_index()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--show", type=int, default=10, help="trials that moved to list")
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    if not a.index.equals(b.index):
        sys.exit("same_study: the runs hold different trials")
    moved = a["outcome"] != b["outcome"]
    print(f"{len(a)} trials; outcome class changed: {int(moved.sum())}")
    if moved.any():
        pairs = (a.loc[moved, "outcome"] + " -> " + b.loc[moved, "outcome"]).value_counts()
        for what, n in pairs.items():
            print(f"  {what}: {n}")
    print(f"success changed: {int((a['success'] != b['success']).sum())}")
    for col in ("n_probes", "time_s", "recoveries"):
        print(f"{col} differs: {int((a[col] != b[col]).sum())}")
    gap = np.abs(a[CONTACTS].to_numpy() - b[CONTACTS].to_numpy()).max(axis=1)
    print(f"final contacts differ: {int((gap > 0).sum())} trials (largest {gap.max():.3g} m)")
    cols = ["object", "controller", "step_size_mm", "outcome", "n_probes"]
    if moved.any() and args.show:
        both = a.loc[moved, cols].join(b.loc[moved, ["outcome", "n_probes"]], rsuffix="_b")
        print(both.head(args.show).to_string())
    return 1 if moved.any() else 0


if __name__ == "__main__":
    sys.exit(main())
