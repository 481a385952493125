"""Every figure the README's "Results of the study sweep" section quotes, from a run.

Reads RUN/trials.parquet, RUN/stats.json and RUN/study.json of `hgjax run
sweeps/paper.toml --out RUN` and prints, in the README's order: success per experiment
and controller with Fisher's p; the findings against the study; the concave cube's
paired outcomes; convex-only success by step size at ×0.5 and ×1.5 and its failures at
×0.5; the random pose on the capped cylinder, paired; the capped cylinder's running time
and its failures at 15°; the timed-out trials' `spread_steps`; the random-pose concave
cube's equilibria under each settling rule.

Usage: python bench/results_numbers.py RUN
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
from scipy.stats import fisher_exact

from hgjax.analysis.stats import paired_outcomes


def main(run: Path) -> None:
    trials = pd.read_parquet(run / "trials.parquet")
    stats = json.loads((run / "stats.json").read_text())
    study = json.loads((run / "study.json").read_text())
    rate = trials.groupby(["experiment", "controller"], sort=False)["success"].mean()

    print("== success by experiment (convex-only, switching, Fisher p)")
    for e in trials["experiment"].unique():
        print(
            f"{e}: {rate[e]['convex']:.1%} {rate[e]['switching']:.1%} "
            f"p = {stats[e]['fisher']['p']:.2g}"
        )

    print("== against the study")
    for f in study:
        p = "–" if f["p"] is None else f"{f['p']:.2g}"
        print(f"{f['id']}: {f['hgjax']} | p {p} | holds {f['holds']}")
    held = sum(bool(f["holds"]) for f in study)
    print(f"{held} of {len(study)} hold")

    print("== concave cube, paired by pose")
    print(stats["concave_cube"]["paired"])

    size = trials[(trials["experiment"] == "size") & (trials["controller"] == "convex")]
    print("== convex-only success by step size (size experiment)")
    print(size.groupby(["scale", "step_size_mm"])["success"].mean().unstack().round(2))
    small = size[size["scale"] == 0.5]
    failed = small[~small["success"]]
    print(
        f"x0.5 convex-only failures: {len(failed)}, of them timeout_equilibrium "
        f"{int((failed['outcome'] == 'timeout_equilibrium').sum())}"
    )

    print("== random pose, capped cylinder, paired by pose")
    cyl = trials[(trials["experiment"] == "random_pose") & (trials["object"] == "capped_cylinder")]
    print(paired_outcomes(cyl))
    ok = cyl.groupby("controller")["success"].agg(["sum", "size"])
    table = [
        [ok.loc[c, "sum"], ok.loc[c, "size"] - ok.loc[c, "sum"]] for c in ("convex", "switching")
    ]
    print(
        f"success {ok['sum'].to_dict()} of {ok['size'].to_dict()}, "
        f"Fisher p = {fisher_exact(table).pvalue:.2g}"
    )

    cylinder = trials[trials["experiment"] == "cylinder"]
    print("== capped cylinder, switching")
    sw = cylinder[cylinder["controller"] == "switching"]
    print(f"mean time: {cylinder.groupby('controller')['time_s'].mean().round(1).to_dict()}")
    at15 = sw[sw["orientation_deg"] == 15]
    small_steps = at15["step_size_mm"] <= 3
    print(
        f"15°: success {int(at15[small_steps]['success'].sum())} of {int(small_steps.sum())}"
        f" at 1-3 mm, {int(at15[~small_steps]['success'].sum())} of "
        f"{int((~small_steps).sum())} at 4-10 mm"
    )
    fail15 = at15[~at15["success"] & ~small_steps]
    print(
        f"their failures: median spread_steps {fail15['spread_steps'].median():.2f}, "
        f"|f_n| {fail15['force_residual'].median():.3f}, "
        f"|m_n| {1000 * fail15['moment_residual'].median():.1f} mm"
    )

    print("== timed-out trials, spread_steps")
    out = trials[trials["outcome"].str.startswith("timeout")]["spread_steps"]
    print(f"{len(out)} timed out")
    for name, share in [
        ("0 (below 0.005)", (out < 0.005).mean()),
        ("0.5-0.55", out.between(0.5, 0.55).mean()),
        ("within 1", (out <= 1).mean()),
        ("within 1.75", (out <= 1.75).mean()),
        ("within 2", (out <= 2).mean()),
    ]:
        print(f"{name}: {share:.1%}")
    print(f"beyond 2: {int((out > 2).sum())}")

    print("== random pose, concave cube: equilibria among the failures, by the rule")
    pose = trials[(trials["experiment"] == "random_pose") & (trials["object"] == "concave_cube")]
    failed = pose[pose["outcome"] != "done"]
    timed_out = failed["outcome"].str.startswith("timeout")
    for steps in (0.5, 1.0, 1.5, 2.0):
        share = (timed_out & (failed["spread_steps"] <= steps)).mean()
        print(f"settled within {steps:g} steps: {share:.0%} of {len(failed)}")


if __name__ == "__main__":
    if len(sys.argv) != 2 or not (Path(sys.argv[1]) / "trials.parquet").exists():
        sys.exit(
            "usage: python bench/results_numbers.py RUN  (a run directory of sweeps/paper.toml)"
        )
    main(Path(sys.argv[1]))
