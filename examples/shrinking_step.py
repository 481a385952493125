"""A grasp law of one's own: the switching law, its step shrinking as the grasp nears.

The built-in laws move every contact by the same fixed step, so a large step oscillates
about the equilibrium and never settles within the done thresholds (the study measured
that). This one scales each step by the net force's residual, |f_n| / `full`, between
`floor` and 1: the whole step far from the grasp, a fraction of it near. Run it against
the built-ins on the concave cube (`shrinking_step.toml`):

    python examples/shrinking_step.py [--trials N] [--out DIR]
    hgjax run examples/shrinking_step.toml --out runs/shrinking_step    # the same run
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp

import hgjax
from hgjax.trial import controller as law


class Shrink(NamedTuple):
    full: float = 0.5  # |f_n| from which on the whole step is taken
    floor: float = 0.2  # the smallest share of the step


def init(params):
    return jnp.bool_(False)  # one finger's belief: is its surface concave?


def update(sensed: hgjax.Sensed, concave, params: Shrink):
    s = sensed.settings  # the run's ControllerParams: beta, gamma, a1, a2, ...
    sigma = law.curvature_signal(sensed.x_prev, sensed.n_prev, sensed.x, sensed.n)
    concave = jnp.where(sensed.touched, law.update_belief(concave, sigma, s), concave)
    f_n, _ = law.net_wrench(sensed.x, sensed.n)
    share = jnp.clip(jnp.linalg.norm(f_n) / params.full, params.floor, 1.0)
    dx = law.displacements(sensed.x, sensed.n, concave, share * sensed.step_size, s)
    return dx, concave


shrinking = hgjax.Controller(init, update, Shrink(), concave=lambda concave: concave)

HERE = Path(__file__).resolve().parent
SWEEP = HERE / "shrinking_step.toml"


def main(out: str | Path = "runs/shrinking_step", trials: int | None = None):
    """Run `shrinking_step.toml` into `out` (report and figures included), with `trials`
    per cell instead of the file's if given; returns the trials as a DataFrame."""
    text = SWEEP.read_text()
    if trials is not None:
        text = re.sub(r"(?m)^trials = \d+", f"trials = {trials}", text)
    sweep = hgjax.parse_sweep(text, str(SWEEP), base_dir=HERE)
    table = hgjax.run_sweep(sweep, out, progress=False)
    rates = table.groupby(["controller", "step_size_mm"])["success"].mean().unstack()
    print(f"success rate by step size (mm):\n{rates.round(2)}")
    return table


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--trials", type=int, help="trials per cell (default: the sweep's)")
    cli.add_argument("--out", default="runs/shrinking_step", help="the run directory")
    args = cli.parse_args()
    main(args.out, args.trials)
