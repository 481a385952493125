"""Tables and arrays: a sweep's rows as the trial's inputs, its results as table columns.

The one place the trial table's columns meet the arrays of `hgjax.trial`: rows of
`sweep.expand` become `rollout.TrialInputs`, a batched `rollout.Result` becomes the
columns of `trials.parquet`, a `rollout.Record` the rows of `records.parquet`.
"""

from __future__ import annotations

import jax
import numpy as np
import pandas as pd

from hgjax.host.sweep import metres
from hgjax.names import CONTROLLERS, OUTCOMES, Outcome
from hgjax.trial import rollout
from hgjax.trial.sensing import seed_words
from scenes.scene import FINGERS


def object_keys(trials: pd.DataFrame) -> list[tuple[str, float]]:
    """The sweep's objects, (object_spec, scale), in order of first appearance: the order
    of the model's stack of meshes."""
    return list(dict.fromkeys(zip(trials["object_spec"], trials["scale"], strict=True)))


def controller_names(trials: pd.DataFrame) -> list[str]:
    """The controllers of a run, the model's order: the built-ins (always, so their
    indices never change), then the others in order of first appearance."""
    return list(dict.fromkeys([*CONTROLLERS, *trials["controller"]]))


def trial_inputs(
    rows: pd.DataFrame, size: int, keys=None, dtype=np.float32, controllers=CONTROLLERS
) -> rollout.TrialInputs:
    """Per-trial inputs of `rows`, padded to `size` by repeating the first row.

    keys: the `object_keys` of the model's stack (None: a stack of one).
    controllers: the names of the model's controllers, in its order (`controller_names`).
    """
    idx = np.concatenate([np.arange(len(rows)), np.zeros(size - len(rows), int)])
    r = rows.iloc[idx]
    if keys is None:
        obj = np.zeros(size, np.int32)
    else:
        index = {key: i for i, key in enumerate(keys)}
        pairs = zip(r["object_spec"], r["scale"], strict=True)
        obj = np.array([index[key] for key in pairs], np.int32)
    # NumPy arrays, which the program's call puts on its devices: `jnp.asarray` would
    # compile a small XLA program per shape and conversion first, and splitting device
    # arrays over several devices another (PERFORMANCE.md v23).
    dtype = jax.dtypes.canonicalize_dtype(dtype)
    return rollout.TrialInputs(
        quat=r[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy(dtype),
        pos=r[["pos_x", "pos_y", "pos_z"]].to_numpy(dtype),
        step_size=np.asarray(metres(r["step_size_mm"].to_numpy()), dtype),
        controller=np.array([controllers.index(c) for c in r["controller"]], np.int32),
        seed=np.asarray(seed_words(r["seed"].to_numpy())),
        obj=obj,
    )


def one_trial(row: pd.DataFrame, keys=None, controllers=CONTROLLERS) -> rollout.TrialInputs:
    """The inputs of the one trial in `row` (a frame of one row), unbatched: what
    `rollout.trace` takes. `keys`, `controllers` as in `trial_inputs`."""
    return jax.tree.map(lambda a: a[0], trial_inputs(row, 1, keys, controllers=controllers))


def result_columns(res: rollout.Result, n: int) -> dict[str, np.ndarray]:
    """The first n trials of a batched `Result` as trials.parquet columns; `held` only in
    physics sensing (a geometric trial's row has none: NaN beside physics trials)."""
    res = jax.tree.map(lambda a: np.asarray(a)[:n], res)
    outcome = np.asarray(OUTCOMES)[res.outcome]
    cols = {
        "success": outcome == Outcome.DONE.label,
        "outcome": outcome,
        "time_s": res.time_s.astype(float),
        "n_probes": res.n_probes.astype(int),
        "recoveries": res.recoveries.astype(int),
        "force_residual": res.force_residual.astype(float),
        "moment_residual": res.moment_residual.astype(float),
        "spread_steps": res.spread_steps.astype(float),
    }
    for i, f in enumerate(FINGERS):
        for j, axis in enumerate("xyz"):
            cols[f"contact_{f}_{axis}"] = res.x[:, i, j].astype(float)
            cols[f"normal_{f}_{axis}"] = res.n[:, i, j].astype(float)
    if res.held is not None:
        cols["held"] = res.held.astype(bool)
    return cols


def record_rows(trial_id: int, rec: rollout.Record) -> pd.DataFrame:
    """The probes of one trial's `Record` up to its end, one row per probe and finger."""
    rec = jax.tree.map(np.asarray, rec)
    last = int(np.argmax(rec.outcome != Outcome.RUNNING)) + 1
    frames = []
    for i, f in enumerate(FINGERS):
        frames.append(
            pd.DataFrame(
                {
                    "trial_id": trial_id,
                    "probe": np.arange(last),
                    "finger": f,
                    "x": rec.x[:last, i, 0],
                    "y": rec.x[:last, i, 1],
                    "z": rec.x[:last, i, 2],
                    "nx": rec.n[:last, i, 0],
                    "ny": rec.n[:last, i, 1],
                    "nz": rec.n[:last, i, 2],
                    "phase": rec.phase[:last, i],
                    "force_residual": rec.force_residual[:last],
                    "moment_residual": rec.moment_residual[:last],
                    "t": rec.t[:last],
                }
            )
        )
    return pd.concat(frames, ignore_index=True)
