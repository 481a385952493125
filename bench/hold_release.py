"""The hold test's releases on the tests' box, in MJX, per squeeze: how far the object
moves let go unpushed, and each push measured from the pose and from that release.

The box of tests/test_physics.py (50 mm, tilted 4° about y, friction `--friction`) is
touched by the physics first touch, then held by `physics.hold`'s motions: squeezed with
each of `--squeeze` N along the sensed normals, let go from the squeezed state once
unpushed and once under each push (`physics.push`). Printed per squeeze: the load cells'
forces at the end of the squeeze, the unpushed release's displacement from the pose, each
push's end from the pose and from the unpushed release's end (mm), and the verdict of
each reference (held if every push's < `physics.HOLD_TOLERANCE`; `physics.hold` uses
the release).

Usage: python bench/hold_release.py [--friction 1.0] [--squeeze 1 5 15]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_physics import PARAMS, _box_model  # noqa: E402

from hgjax.trial import physics  # noqa: E402
from hgjax.trial.probe import Pose  # noqa: E402


def releases(model, params, pose, at):
    """(the squeeze's load-cell forces (k, 3), every release's end (PUSHES, 3)) of the
    hold at `at` (`physics.releases`)."""
    settled, ends = physics.releases(model, params, pose, at)
    return physics._load(model.physics, settled)[0], ends


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--friction", type=float, default=1.0)
    p.add_argument("--squeeze", type=float, nargs="+", default=[1.0, 5.0, 15.0])
    args = p.parse_args()
    rot = Rotation.from_rotvec([0.0, np.radians(4.0), 0.0])
    pose = Pose(rot=jnp.asarray(rot.as_matrix()), pos=jnp.zeros(3), obj=jnp.int32(0))
    model = _box_model(args.friction)
    touch, _ = jax.jit(physics.first_touch)(model, PARAMS, pose)
    run = jax.jit(releases)
    tol = physics.HOLD_TOLERANCE * 1e3
    print(f"box at friction {args.friction:g}; displacements in mm; held if every push's < {tol:g}")
    for squeeze in args.squeeze:
        force, ends = run(model, PARAMS.replace(hold_squeeze=squeeze), pose, touch.at)
        ends = np.asarray(ends) * 1e3
        from_pose = np.linalg.norm(ends - np.asarray(pose.pos) * 1e3, axis=-1)
        from_rest = np.linalg.norm(ends[1:] - ends[0], axis=-1)
        forces = "/".join(f"{f:.2f}" for f in np.linalg.norm(np.asarray(force), axis=-1))
        print(
            f"squeeze {squeeze:g} N (load cells {forces} N): unpushed {from_pose[0]:.2f}; "
            f"pushes from the pose {' '.join(f'{v:.2f}' for v in from_pose[1:])} "
            f"(held {bool(np.all(from_pose[1:] < tol))}); from the release "
            f"{' '.join(f'{v:.2f}' for v in from_rest)} (held {bool(np.all(from_rest < tol))})"
        )


if __name__ == "__main__":
    main()
