"""How far the hold test's pushes move a pinched box, in MuJoCo C, per contact model.

The box of tests/test_physics.py (50 mm) is pinched between the fingertips on a line
`--offsets` millimetres above its centre (the trial's first touch on quick-physics's cube
met it 4.5 mm off), squeezed by setpoints 2 mm inside its faces for 60 steps with the
object held, then let go and pushed with `physics.HOLD_FORCE` along ±x, ±y, ±z for
`physics.HOLD_STEPS` steps, each from the squeezed state. Printed: the box centre's
displacement after 25, 50 and 100 steps of each push, for the contact model of
`scenes.physics` and for the one before it (point contacts, pyramidal cones, impratio 1).
A displacement that keeps growing is slip; one that stops is the servos' and contacts'
give. MuJoCo C steps the same model MJX does (tests/test_physics.py), without a compile.

Usage:
  python bench/physics_hold.py [--offsets 0 4.5]
"""

from __future__ import annotations

import argparse
import os

import mujoco
import numpy as np
import trimesh

from hgjax.trial import physics
from scenes import physics as scene
from scenes.scene import open_pose

BOX = 0.05


def box_model(old: bool) -> mujoco.MjModel:
    m = scene.physics_model([trimesh.creation.box(extents=(BOX,) * 3).vertices])
    if old:  # the contact model before CONDIM and IMPRATIO
        m.geom_condim[:] = 3
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        m.opt.impratio = 1.0
    return m


def pushes(m: mujoco.MjModel, z: float) -> np.ndarray:
    """(6 pushes, 3 times) displacement of the box's centre, m."""
    r = scene.TIP_RADIUS
    target = lambda gap: np.array([[BOX / 2 + r + gap, 0, z], [-(BOX / 2 + r + gap), 0, z]])  # noqa: E731
    q_touch = scene.centre_ik(open_pose(), target(-0.0001))
    d = mujoco.MjData(m)
    d.qpos[:8] = q_touch
    d.ctrl[:] = scene.centre_ik(q_touch, target(-0.002))
    obj0 = m.qpos0[8:].copy()
    for _ in range(60):
        d.qpos[8:], d.qvel[8:] = obj0, 0.0
        mujoco.mj_step(m, d)
    d.qpos[8:], d.qvel[8:] = obj0, 0.0
    kind = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, kind))
    mujoco.mj_getState(m, d, state, kind)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.OBJECT_BODY)
    out = []
    for i in range(physics.PUSHES):
        mujoco.mj_setState(m, d, state, kind)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[body, :3] = np.asarray(physics.push(i))
        path = []
        for _ in range(physics.HOLD_STEPS):
            mujoco.mj_step(m, d)
            path.append(np.linalg.norm(d.qpos[8:11] - obj0[:3]))
        out.append([path[24], path[49], path[-1]])
    return np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0, 4.5], help="mm")
    args = ap.parse_args()
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    names = ("+x", "+y", "+z", "-x", "-y", "-z")
    print(f"displacement (mm) after 25 / 50 / {physics.HOLD_STEPS} steps of each push; "
          f"held if all < {physics.HOLD_TOLERANCE * 1e3:g} mm")  # fmt: skip
    for z in args.offsets:
        for label, old in (("condim 3, pyramidal, impratio 1", True), ("scenes.physics", False)):
            out = pushes(box_model(old), z * 1e-3) * 1e3
            held = bool(np.all(out[:, -1] < physics.HOLD_TOLERANCE * 1e3))
            cells = "  ".join(
                f"{n} {a:.2f}/{b:.2f}/{c:.2f}" for n, (a, b, c) in zip(names, out, strict=True)
            )
            print(f"offset {z:3.1f} mm  {label:<32} {cells}  held {held}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
