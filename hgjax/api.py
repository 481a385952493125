"""The Python entry points, for notebooks and scripts: a sweep to a table, one trial to
its per-probe record. Both take controllers of anyone's own (`hgjax.Controller`).

    import hgjax
    trials = hgjax.run_sweep("sweeps/quick.toml")          # a pandas DataFrame
    one = hgjax.simulate_trial("concave_cube", "switching", step_size_mm=4)
    one.result["outcome"], one.probes                       # its end, its probes
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from hgjax.errors import UserError
from hgjax.host.sweep import Sweep, load_sweep, metres
from hgjax.trial.laws import Controller
from hgjax.trial.params import ControllerParams


def run_sweep(
    sweep: Sweep | str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    chunk_size: int | None = None,
    lanes: int | None = None,
    progress: bool = True,
    report: bool | None = None,
) -> pd.DataFrame:
    """Run every trial of a sweep and return the trials, one row per trial.

    The same run as `hgjax run SWEEP --out OUT`: the same table, trial for trial. It runs
    on JAX's devices as this process has them: on a CPU, one device unless
    `JAX_NUM_CPU_DEVICES` was set before JAX was imported (the command sets one per core,
    `hgjax.host.cores`), which only changes the speed.

    Args:
      sweep: a sweep file's path, or a `Sweep` (`hgjax.load_sweep`, `hgjax.parse_sweep`
        for TOML text). Its `controllers` may name controllers of one's own by import
        path, `"mylab.laws:hysteresis"` (`sweeps/README.md`).
      out: the run directory to write, or to continue where a run stopped; None runs in
        a temporary directory, removed afterwards.
      chunk_size: trials per batch (default: the sweep's, else the device's).
      lanes: lanes of the lane pool (default: by device and chunk).
      progress: a progress bar on stderr.
      report: also write summary.csv, stats.json, the figures and report.md into `out`
        (default: when `out` is given).

    Returns:
      The trials (`trials.parquet`): the sweep's columns (experiment, object, scale,
      controller, step_size_mm, orientation_deg, seed, pose, trial_id, ...) and the
      results (success, outcome, time_s, n_probes, force_residual, moment_residual,
      final contacts and normals, ...).

    Raises:
      UserError: the sweep cannot run (one line naming the file and the field), or `out`
        holds another sweep's run.
    """
    from hgjax.host import rundir, runner

    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    options = {"chunk_size": chunk_size, "lanes": lanes, "progress": progress}
    if out is None:
        with tempfile.TemporaryDirectory(prefix="hgjax-") as tmp:
            path = runner.run_sweep(sweep, Path(tmp) / "run", report=bool(report), **options)
            return pd.read_parquet(path / rundir.TABLE)
    path = runner.run_sweep(sweep, Path(out), report=report is None or report, **options)
    return pd.read_parquet(path / rundir.TABLE)


class TrialRecord(NamedTuple):
    """One trial simulated by `simulate_trial`."""

    result: dict[str, Any]
    """Its row of results as `trials.parquet` has them: success, outcome, time_s,
    n_probes, recoveries, force_residual, moment_residual, spread_steps, and the final
    contacts and normals (contact_r_x, ..., normal_l_z)."""
    probes: pd.DataFrame
    """Its per-probe record, as `records.parquet` has it: one row per probe (0 = the
    first touch) and finger, with the contact (x, y, z, m), the sensed normal (nx, ny,
    nz), the finger's `hgjax.Phase` (phase), the residuals and the time t (s)."""


def simulate_trial(
    object: str = "concave_cube",
    controller: str | Controller = "switching",
    step_size_mm: float = 4.0,
    orientation_deg: float = 0.0,
    *,
    scale: float = 1.0,
    position_mm=(0.0, 0.0, 0.0),
    quat=None,
    seed: int = 0,
    params: ControllerParams | None = None,
    dtype=np.float32,
) -> TrialRecord:
    """One trial, from the open hand to its outcome, with its whole per-probe record.

    The trial a sweep's row with these values runs (its pose: `orientation_deg` about
    the world y axis, plus the row's `perturb_deg`, and `position_mm`), on the same
    program, compiled once per object size and controller.

    Args:
      object: a built-in object (`sphere`, `cube`, `concave_cube`, `capped_cylinder`,
        or one with other dimensions, `"concave_cube(rim_mm=25)"`) or a mesh file's path.
      controller: `"convex"`, `"switching"`, an import path `"module:attribute"`, or a
        `hgjax.Controller` object itself.
      step_size_mm: the trial's step size, mm.
      orientation_deg: the object's rotation about the world y axis, degrees.
      scale: the object's size factor.
      position_mm: the object's position, mm.
      quat: the object's orientation as a unit quaternion, wxyz (MuJoCo's order, as the
        table's quat_w … quat_z); given, it replaces `orientation_deg`.
      seed: the trial's seed; it draws the sensing noise alone (none by default).
      params: the run's `ControllerParams` (default: hgjax's defaults).
      dtype: `np.float32`, as runs compute, or `np.float64`, to compare a trial with
        its plain NumPy twin (`hgjax.reference.serial.simulate`, float64); float64
        needs `jax.config.update("jax_enable_x64", True)` first.

    Returns:
      A `TrialRecord`: the trial's results and its per-probe record.

    Raises:
      UserError: a bad object, controller or value, in one line.
    """
    import jax
    from scipy.spatial.transform import Rotation

    from hgjax.host import columns, controllers, program
    from hgjax.trial import laws, rollout
    from hgjax.trial.kinematics import make_hand
    from hgjax.trial.model import Model
    from hgjax.trial.sensing import seed_words
    from scenes.scene import build_scene
    from scenes.triangles import padded, stack

    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise UserError(f"simulate_trial: dtype must be float32 or float64, got {dtype}")
    if dtype == np.float64 and not jax.config.jax_enable_x64:
        raise UserError(
            "simulate_trial: float64 needs jax.config.update('jax_enable_x64', True) first"
        )
    step_size_mm, scale = _positive("step_size_mm", step_size_mm), _positive("scale", scale)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise UserError(f"simulate_trial: seed must be an integer in [0, 2**63), got {seed!r}")
    if isinstance(controller, Controller):
        controllers.check(controller)
        law = controller
    elif isinstance(controller, str):
        law = controllers.resolve(controller)
    else:
        raise UserError(
            "simulate_trial: controller must be a name, an import path 'module:attribute' "
            f"or a hgjax.Controller, got a {type(controller).__name__}"
        )
    builtin = [i for i, c in enumerate(laws.BUILTINS) if c is law]
    lineup = list(laws.BUILTINS) + ([] if builtin else [law])
    params = ControllerParams() if params is None else params
    scene = build_scene(object, scale)
    device = jax.local_devices()[0]
    program.enable_compilation_cache()
    objects = stack([scene.triangles(pad_to=padded(len(scene.mesh.faces)), dtype=dtype)])
    model = Model(make_hand(), objects, program.clustered(device.platform, trials=1))
    model = model.with_controllers(lineup)
    if quat is None:  # as the sweep poses a trial (`sweep.expand`)
        xyzw = Rotation.from_euler("y", float(orientation_deg), degrees=True)
        quat = xyzw.as_quat(canonical=True)[[3, 0, 1, 2]]
    elif np.shape(quat) != (4,) or not np.isclose(np.linalg.norm(quat), 1.0):
        raise UserError(
            f"simulate_trial: quat must be a unit quaternion (w, x, y, z), got {quat!r}"
        )
    inputs = rollout.TrialInputs(
        quat=np.asarray(quat, dtype),
        pos=np.asarray(metres(np.asarray(position_mm, float)), dtype),
        step_size=np.asarray(metres(float(step_size_mm)), dtype),
        controller=np.int32(builtin[0] if builtin else len(laws.BUILTINS)),
        seed=seed_words(seed),
        obj=np.int32(0),
    )
    res, rec = rollout.traced(model, params, inputs, probes=rollout.max_probes(params))
    row = columns.result_columns(jax.tree.map(lambda a: np.asarray(a)[None], res), 1)
    result = {key: value[0].item() for key, value in row.items()}
    probes = columns.record_rows(0, rec).drop(columns="trial_id")
    return TrialRecord(result, probes)


def _positive(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and number > 0) or isinstance(value, bool):
        raise UserError(f"simulate_trial: {name} must be a positive number, got {value!r}")
    return number
