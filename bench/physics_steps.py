"""Physics steps per second of the servoed, sensing hand on one object, MJX against MuJoCo C.

    PYTHONPATH=$PWD python3 bench/physics_steps.py [--batch 8] [--steps 200] [--object cube]

A batch of hands presses the object (both fingertips in contact, the object held in
place as the search holds it) for `--steps` steps: MJX `jax.vmap` over the batch inside
one jitted `lax.scan`, float32 as the runner runs it; then MuJoCo C's `mj_step` on one
core for the same steps of one hand. Prints compile time, steps/s (hand-steps: batch ×
steps per second) and the ratio. The object is one convex piece, its mesh's hull.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from hgjax.trial import physics
from hgjax.trial.probe import Pose
from scenes import physics as scene
from scenes.scene import OPEN_TIP, build_scene, open_pose


def pressing_pose(mj_model, half: float):
    """Joint setpoints that press both fingertips onto the object's sides x = ±half, and
    the joint angles after 300 steps of MuJoCo C toward them: the fingertip centres' IK
    targets 1 mm inside the surface, on the closing line."""
    side = np.array([1.0, -1.0])[:, None]
    targets = np.c_[side * (half + scene.TIP_RADIUS - 0.001), np.full((2, 2), OPEN_TIP[1:])]
    target = scene.centre_ik(open_pose(), targets)
    d = mujoco.MjData(mj_model)
    q = open_pose()
    d.qpos[:8] = q
    d.ctrl[:] = target
    for _ in range(300):
        mujoco.mj_step(mj_model, d)
        d.qpos[8:] = mj_model.qpos0[8:]
        d.qvel[8:] = 0.0
    return d.qpos[:8].copy(), target, d.ncon


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--object", default="cube")
    args = ap.parse_args()

    mesh = build_scene(args.object).mesh
    mj_model = scene.physics_model([mesh.vertices])
    q, ctrl, ncon = pressing_pose(mj_model, float(mesh.bounds[1, 0]))
    phys = physics.make_physics(mj_model)
    pose = Pose(rot=jnp.eye(3), pos=jnp.zeros(3), obj=jnp.int32(0))
    d0 = physics.rest(phys, pose, jnp.asarray(q, jnp.float32)).replace(
        ctrl=jnp.asarray(ctrl, jnp.float32)
    )

    def run(d):
        return jax.lax.scan(lambda d, _: (physics.step(phys, d, d0), None), d, None, args.steps)[0]

    batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (args.batch,) + a.shape), d0)
    f = jax.jit(jax.vmap(run))
    t = time.perf_counter()
    f = f.lower(batch).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(f(batch))
    t = time.perf_counter()
    out = jax.block_until_ready(f(batch))
    mjx_s = time.perf_counter() - t

    d = mujoco.MjData(mj_model)
    d.qpos[:8], d.ctrl[:] = q, ctrl
    t = time.perf_counter()
    for _ in range(args.steps):
        d.qpos[8:] = mj_model.qpos0[8:]
        d.qvel[8:] = 0.0
        mujoco.mj_step(mj_model, d)
    c_s = time.perf_counter() - t

    mjx_rate = args.batch * args.steps / mjx_s
    c_rate = args.steps / c_s
    force = np.linalg.norm(np.asarray(out.sensordata[0, :3]))
    print(
        f"{args.object}: {mj_model.ngeom} geoms, contacts while pressing (C) {ncon}, "
        f"fingertip force {force:.2f} N"
    )
    print(f"MJX  batch {args.batch}: compile {compile_s:.1f} s, {mjx_rate:,.0f} steps/s")
    print(f"MuJoCo C, one core: {c_rate:,.0f} steps/s; MJX / C = {mjx_rate / c_rate:.3f}")


if __name__ == "__main__":
    with jax.enable_x64(False):
        main()
