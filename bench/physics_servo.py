"""How the physics hand's servos settle, and how hard a press pushes (MuJoCo C).

    PYTHONPATH=$PWD python3 bench/physics_servo.py

MuJoCo C steps the same model as MJX (tests/test_physics.py: equal to 1e-16 rad), on one
core and far faster, so the servo's constants (`scenes.physics.KP`, `KV`, `TIMESTEP`,
`CONTACT_TIME`) and the probe's (`hgjax.trial.physics.SETTLE_STEPS`) are measured here:

* free motion: every hinge's setpoint jumps by 0.2 rad from the open hand; the steps
  until every joint is within 1% of the jump, and the overshoot;
* a press: both fingertips resting on the sides of the 50 mm box, the setpoints moved by
  Jᵀ F / KP for a 1 N push along −n (what `physics._press` commands); the steps until
  the load cell is within 1e-3 of its final force, that force, and how deep the tip sank
  (MuJoCo's contact distance) — at the chosen contact time constant and at MuJoCo's
  default (0.02 s).
"""

from __future__ import annotations

import mujoco
import numpy as np

from hgjax.trial.physics import PRESS_FORCE, SETTLE_STEPS
from scenes import physics as scene
from scenes.scene import open_pose

BOX = 0.05


def settle_steps(error, tol):
    """The first step from which |error| stays below tol."""
    above = np.nonzero(np.abs(error) > tol)[0]
    return 0 if len(above) == 0 else int(above[-1]) + 1


def free_motion(m):
    d = mujoco.MjData(m)
    q0 = open_pose()
    d.qpos[:8] = q0
    target = np.clip(q0 + 0.2, m.jnt_range[:8, 0], m.jnt_range[:8, 1])
    d.ctrl[:] = target
    traj = []
    for _ in range(200):
        mujoco.mj_step(m, d)
        traj.append(d.qpos[:8].copy())
    rel = (np.array(traj) - target) / (target - q0)  # -1 at the start, 0 on target
    steps = settle_steps(np.abs(rel).max(axis=1), 0.01)
    return steps, max(rel.max(), 0.0)


def press(m, contact_time):
    m.geom_solref[:, 0] = contact_time
    side = np.array([1.0, -1.0])[:, None]
    centres = np.c_[side * (BOX / 2 + scene.TIP_RADIUS), np.zeros((2, 2))]
    q = scene.centre_ik(open_pose(), centres)
    d = mujoco.MjData(m)
    d.qpos[:8] = q
    mujoco.mj_forward(m, d)
    ctrl = q.copy()
    for i, site in enumerate(scene.CENTRE_SITES):
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac, None, m.site(site).id)
        push = PRESS_FORCE * np.array([-side[i, 0], 0.0, 0.0])
        ctrl[4 * i : 4 * i + 4] += jac[:, 4 * i : 4 * i + 4].T @ push / scene.KP
    d.ctrl[:] = ctrl
    force = []
    for _ in range(200):
        d.qpos[8:], d.qvel[8:] = m.qpos0[8:], 0.0
        mujoco.mj_step(m, d)
        force.append(np.linalg.norm(d.sensordata[:3]))
    force = np.array(force)
    steps = settle_steps((force - force[-1]) / force[-1], 1e-3)
    return steps, force[-1], -min(c.dist for c in d.contact[: d.ncon])


def main():
    m = scene.physics_model([np.array(np.meshgrid(*[[-BOX / 2, BOX / 2]] * 3)).reshape(3, -1).T])
    dt = m.opt.timestep
    steps, overshoot = free_motion(m)
    print(f"timestep {dt * 1e3:.1f} ms, KP {scene.KP} N m/rad, KV {scene.KV} N m s/rad")
    print(
        f"free motion, 0.2 rad on every hinge: within 1% after {steps} steps "
        f"({steps * dt:.3f} s), overshoot {overshoot:.2%}"
    )
    for label, tc in (("chosen", scene.CONTACT_TIME), ("MuJoCo default", 0.02)):
        steps, force, depth = press(m, tc)
        print(
            f"press of {PRESS_FORCE} N, contact time {tc * 1e3:.0f} ms ({label}): "
            f"within 1e-3 after {steps} steps ({steps * dt:.3f} s; SETTLE_STEPS "
            f"{SETTLE_STEPS}), force {force:.3f} N, tip {depth * 1e3:.2f} mm deep"
        )


if __name__ == "__main__":
    main()
