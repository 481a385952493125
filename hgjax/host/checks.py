"""A sweep checked before a run writes anything: its size, every object, every fit.

A run directory is claimed only once these pass, so a bad input leaves nothing behind:
a sweep too large for this machine's memory, a mesh that does not load (open, garbage,
empty, the wrong size, in millimetres), or an object wider than the open hand in every
pose of its experiment. Each is one `UserError` line. No JAX here.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from hgjax.errors import UserError
from hgjax.host.sweep import Sweep, expand, plan
from scenes.scene import OPEN_TIP, Scene, build_scene

BYTES_PER_TRIAL = 4096
"""Host memory a trial takes during a run, with room to spare. Measured with the study's
sweep at 100 trials a cell (72,400 trials, chunks of 16,384): the process's peak resident
memory grew by 700 bytes a trial expanding the sweep, and by 2,240 once the finished
chunks had been gathered, sorted and written as the table."""
POSE_BLOCK = 4096
"""Poses whose reach toward the fingertips is computed at once."""


def _where(sweep: Sweep) -> str:
    return str(sweep.path) if sweep.path is not None else sweep.name


def memory_bytes() -> int | None:
    """This machine's physical memory, or None where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def trials_of(sweep: Sweep) -> pd.DataFrame:
    """`expand(sweep)`, refused beforehand if its trials could not be held in memory."""
    total = plan(sweep)["trials"]
    have = memory_bytes()
    if have is not None and total * BYTES_PER_TRIAL > have:
        raise UserError(
            f"{_where(sweep)}: {total:,} trials would need about "
            f"{_size(total * BYTES_PER_TRIAL)} of memory, more than this machine's "
            f"{_size(have)}; run fewer (trials, factors or experiments), or split the sweep"
        )
    return expand(sweep)


def scenes_of(sweep: Sweep, trials: pd.DataFrame) -> dict[tuple[str, float], Scene]:
    """Every object of the sweep at every scale, built (each mesh checked as it loads),
    in order of first appearance; refused if one fits the open hand in no pose of an
    experiment."""
    scenes = {}
    for exp, rows in trials.groupby("experiment", sort=False):
        for (spec, scale), poses in rows.groupby(["object_spec", "scale"], sort=False):
            where = f"{_where(sweep)}: experiment {exp!r}"
            if (spec, scale) not in scenes:
                try:
                    scenes[spec, scale] = build_scene(spec, scale)
                except UserError as err:
                    raise UserError(f"{where}: {err}") from None
            _check_fit(scenes[spec, scale], poses, where)
    return scenes


def reach(mesh_points: np.ndarray, poses: pd.DataFrame) -> np.ndarray:
    """How far the object reaches along the fingers' axis (world x) from the hand's
    centre, toward either fingertip, in each pose (N,), m: max |x| of its points."""
    quat = poses[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy()
    pos_x = poses["pos_x"].to_numpy()
    out = np.empty(len(poses))
    for i in range(0, len(poses), POSE_BLOCK):
        block = slice(i, i + POSE_BLOCK)
        rows = Rotation.from_quat(quat[block]).as_matrix()[:, 0, :]  # world x of each point
        x = rows @ mesh_points.T + pos_x[block, None]
        out[block] = np.abs(x).max(axis=1)
    return out


def _check_fit(scene: Scene, poses: pd.DataFrame, where: str) -> None:
    """Refuse an object that reaches the open fingertips in every pose: each trial of it
    would end unreachable, with no probe."""
    opening = float(OPEN_TIP[0])
    nearest = float(reach(scene.mesh.convex_hull.vertices, poses).min())
    if nearest >= opening:
        raise UserError(
            f"{where}: object {scene.label!r} (scale {scene.scale:g}) does not fit in the "
            f"open hand in any of its poses: it spans at least {2000 * nearest:.1f} mm "
            f"along the fingers' axis, and the open fingertips are {2000 * opening:.0f} mm "
            "apart; use a smaller scale or object"
        )
