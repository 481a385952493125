"""How far the hold test's pushes move a pinched box, in MuJoCo C, per contact model.

The box of tests/test_physics.py (50 mm) is pinched between the fingertips on a line
`--offsets` millimetres above its centre (the trial's first touch on quick-physics's cube
met it 4.5 mm off), squeezed by setpoints 2 mm inside its faces for 60 steps with the
object held, then let go for `physics.HOLD_STEPS` steps, each time from the squeezed
state: once unpushed ("none"), then pushed with `physics.HOLD_FORCE` along ±x, ±y, ±z.
Printed: the box centre's displacement after 25, 50 and 100 steps of each (the unpushed
release's from where the box was held, each push's from the unpushed release at the same
step, as `physics.hold` measures), for the contact model of
`scenes.physics` and for the one before it (point contacts, pyramidal cones, impratio 1).
A displacement that keeps growing is slip; one that stops is the servos' and contacts'
give. MuJoCo C steps the same model MJX does (tests/test_physics.py), without a compile.

With `--run DIR` the same pushes act on the done grasps of a run's physics trials
instead: each trial's object in its pieces (the experiment's CoACD threshold) at the
trial's pose, the fingertips touching at its final contacts and squeezed 2 mm along its
sensed normals (`--squeeze-mm`; the trial's own squeeze presses with
`physics.PRESS_FORCE` instead).
Printed per trial: where the contacts are on the object (in its frame, mm), the line
between them's distance from the object's centre, and each push's displacement.

Usage:
  python bench/physics_hold.py [--offsets 0 4.5]
  python bench/physics_hold.py --run DIR [--experiment ID]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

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
    """(pushes, 3 times) displacement of the box's centre, m (`pushed`)."""
    r = scene.TIP_RADIUS
    target = lambda gap: np.array([[BOX / 2 + r + gap, 0, z], [-(BOX / 2 + r + gap), 0, z]])  # noqa: E731
    return pushed(m, target(-0.0001), target(-0.002), m.qpos0[8:].copy())[0]


def pushed(m: mujoco.MjModel, touch, squeeze, obj0) -> tuple[np.ndarray, np.ndarray]:
    """(`physics.PUSHES`, 3 times) displacement of the object's centre, m — the unpushed
    release's from where it was held, each push's from the unpushed release at the same
    step (as `physics.hold` measures) — and the load cells' force at the end of the
    squeeze (k,), N: the fingertip centres at `touch` (k, 3),
    their setpoints at `squeeze`, the object at `obj0` (7,) held for 60 steps, then let
    go under each push."""
    q_touch = scene.centre_ik(open_pose(), touch)
    d = mujoco.MjData(m)
    d.qpos[:8] = q_touch
    d.ctrl[:] = scene.centre_ik(q_touch, squeeze)
    for _ in range(60):
        d.qpos[8:], d.qvel[8:] = obj0, 0.0
        mujoco.mj_step(m, d)
    d.qpos[8:], d.qvel[8:] = obj0, 0.0
    adr = [
        m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)]
        for n in scene.FORCE_SENSORS
    ]
    force = np.array([np.linalg.norm(d.sensordata[a : a + 3]) for a in adr])
    kind = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, kind))
    mujoco.mj_getState(m, d, state, kind)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.OBJECT_BODY)
    paths = []
    for i in range(physics.PUSHES):
        mujoco.mj_setState(m, d, state, kind)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[body, :3] = np.asarray(physics.push(i))
        path = []
        for _ in range(physics.HOLD_STEPS):
            mujoco.mj_step(m, d)
            path.append(d.qpos[8:11].copy())
        paths.append(np.array(path)[[24, 49, -1]])
    paths = np.array(paths)  # (pushes, 3 times, 3)
    # The unpushed release from where the object was held; each push from that release.
    reference = np.concatenate(
        [np.broadcast_to(obj0[:3], paths[:1].shape), np.repeat(paths[:1], len(paths) - 1, 0)]
    )
    out = np.linalg.norm(paths - reference, axis=-1)
    return out, force


NAMES = ("none", "+x", "+y", "+z", "-x", "-y", "-z")


def cells(out: np.ndarray) -> str:
    return "  ".join(
        f"{n} {a:.2f}/{b:.2f}/{c:.2f}" for n, (a, b, c) in zip(NAMES, out, strict=True)
    )


def run_grasps(run: Path, experiment: str | None, squeezes_mm) -> None:
    """The pushes on each done physics trial's grasp of the run in `run`, squeezed by
    setpoints each of `squeezes_mm` inside the surface."""
    import pandas as pd

    from hgjax.host.sweep import load_sweep
    from hgjax.trial.geometry import quat_to_mat
    from scenes import decompose
    from scenes.scene import FINGERS, build_scene

    sweep = load_sweep(run / "sweep.toml")
    table = pd.read_parquet(run / "trials.parquet")
    coacd = {e.id: e.coacd() for e in sweep.experiments}
    done = table[table["experiment"].map(coacd).notna() & (table["outcome"] == "done")]
    if experiment is not None:
        done = done[done["experiment"] == experiment]
    models = {}
    r = scene.TIP_RADIUS
    for _, t in done.iterrows():
        key = (t["experiment"], t["object_spec"])
        if key not in models:
            mesh = build_scene(t["object_spec"]).mesh
            models[key] = scene.physics_model(decompose.pieces(mesh, coacd[t["experiment"]]))
        x = np.array([[t[f"contact_{f}_{a}"] for a in "xyz"] for f in FINGERS])
        n = np.array([[t[f"normal_{f}_{a}"] for a in "xyz"] for f in FINGERS])
        pos = np.array([t["pos_x"], t["pos_y"], t["pos_z"]])
        quat = np.array([t["quat_w"], t["quat_x"], t["quat_y"], t["quat_z"]])
        rot = np.asarray(quat_to_mat(quat))
        local = (x - pos) @ rot  # the contacts in the object's frame
        line = local[1] - local[0]
        off = np.linalg.norm(np.cross(-local[0], line)) / np.linalg.norm(line)
        print(
            f"trial {t['trial_id']} {t['experiment']} {t['controller']} held {t['held']}"
            f"\n  contacts (mm, object frame) {np.round(local * 1e3, 1).tolist()}; "
            f"their line {off * 1e3:.1f} mm from the centre"
        )
        for mm in squeezes_mm:
            inside = x + (r - mm * 1e-3) * n
            out, force = pushed(models[key], x + (r - 0.0001) * n, inside, np.r_[pos, quat])
            out *= 1e3
            held = bool(np.all(out[1:, -1] < physics.HOLD_TOLERANCE * 1e3))
            print(f"  squeeze {mm:g} mm ({'/'.join(f'{f:.2f}' for f in force)} N): "
                  f"{cells(out)}  held {held}")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0, 4.5], help="mm")
    ap.add_argument("--run", type=Path, help="a run directory: push its done physics grasps")
    ap.add_argument("--experiment", help="with --run: this experiment's trials only")
    ap.add_argument("--squeeze-mm", type=float, nargs="+", default=[2.0], help="with --run")
    args = ap.parse_args()
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"displacement (mm) after 25 / 50 / {physics.HOLD_STEPS} steps of each release "
          f"(a push's from the unpushed one's); held if every push's < "
          f"{physics.HOLD_TOLERANCE * 1e3:g} mm")  # fmt: skip
    if args.run is not None:
        run_grasps(args.run, args.experiment, args.squeeze_mm)
        return 0
    for z in args.offsets:
        for label, old in (("condim 3, pyramidal, impratio 1", True), ("scenes.physics", False)):
            out = pushes(box_model(old), z * 1e-3) * 1e3
            held = bool(np.all(out[1:, -1] < physics.HOLD_TOLERANCE * 1e3))
            print(f"offset {z:3.1f} mm  {label:<32} {cells(out)}  held {held}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
