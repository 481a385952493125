"""Per-probe records of typical failures of a finished run: settled, or cycling?

Usage: python bench/failure_records.py RUN_DIR [N]

For each (experiment, controller, failure outcome) of the study's concave objects and
the sphere, N trials (default 4, drawn with a fixed seed) are re-simulated from their
inputs with their whole per-probe record (`rollout.trace`, the run's own parameters).
Each line gives, over the last probes of the search and in step sizes: the largest
distance of a contact from its mean over the last 16 probes (`spread16`, what
`SETTLED_STEPS` is compared with) and over the last 64 (`spread64`), the drift between
the mean contacts of the first and second halves of those 64, and the range of the net
force |f_n| and moment |m_n| (mm) over the last 16 probes. A settled search jitters
about one point (spread16 up to about a step, no drift, residuals stuck above the done
thresholds); a cycling one wanders.
"""

import sys
from functools import partial
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from hgjax.host import checks, columns, program
from hgjax.host.sweep import parse_sweep
from hgjax.trial import rollout

EXPERIMENTS = ("sphere", "cylinder", "concave_cube")


def main(run: Path, n: int) -> None:
    sweep = parse_sweep((run / "sweep.toml").read_text(), str(run / "sweep.toml"), run)
    trials = pd.read_parquet(run / "trials.parquet")
    keys = columns.object_keys(trials)
    scenes = checks.scenes_of(sweep, trials)
    model = program.make_model(jax.local_devices(), [scenes[k] for k in keys])
    failed = trials[~trials["success"] & trials["experiment"].isin(EXPERIMENTS)]
    groups = failed.groupby(["experiment", "controller", "outcome"], sort=True)
    picks = pd.concat([g.sample(min(n, len(g)), random_state=0) for _, g in groups])
    params = {e.id: e.params() for e in sweep.experiments}
    probes = max(rollout.max_probes(p) for p in params.values())
    trace = jax.jit(jax.vmap(partial(rollout.trace, probes=probes), in_axes=(None, None, 0)))
    for exp, rows in picks.groupby("experiment", sort=False):
        _, rec = trace(model, params[exp], columns.trial_inputs(rows, len(rows), keys))
        rec = jax.tree.map(np.asarray, rec)
        for i, (_, row) in enumerate(rows.iterrows()):
            last = int(np.argmax(rec.outcome[i] != rollout.Outcome.RUNNING))
            x, step = rec.x[i, : last + 1], row["step_size_mm"] / 1000
            w16, w64 = x[-16:], x[-64:]
            spread16 = float(rollout.spread(w16)) / step
            spread64 = float(rollout.spread(w64)) / step
            half = len(w64) // 2
            drift = np.max(np.linalg.norm(w64[:half].mean(0) - w64[half:].mean(0), axis=-1)) / step
            f = rec.force_residual[i, last - 15 : last + 1]
            m = rec.moment_residual[i, last - 15 : last + 1] * 1000
            print(
                f"{exp:12s} {row['controller']:9s} {row['outcome']:19s} step {step * 1000:4.0f} mm"
                f" orientation {row['orientation_deg']:4.0f}  probes {last:3d}  spread16 "
                f"{spread16:4.2f}  spread64 {spread64:4.2f}  drift {drift:4.2f}  |f_n| "
                f"{f.min():.2f}-{f.max():.2f}  |m_n| {m.min():.1f}-{m.max():.1f} mm"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 4)
