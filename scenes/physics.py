"""The hand and an object for physics sensing: servoed joints, load cells, a free object.

The hand of `hand.xml` gains what a real one has: a position servo on each of its 8
hinges, and in each fingertip a 6-axis load cell — the rounded tip is a body of its own,
welded to the distal link, holding a sphere of the tip's radius and a site at the
sphere's centre that carries a `<force>` and a `<torque>` sensor (the wrench the distal
link passes to the tip, in the site's frame, about the centre). The object is one body
with a free joint and one convex mesh geom per piece of its decomposition (a convex
object is one piece, its hull); the trial holds it in place during the search and lets
go only for the hold test (`hgjax.trial.physics.hold`).

Only fingertips collide, and only with the object's pieces. The links do not: a link
capsule against up to ~180 pieces would be six times the fingertips' pairs, and the
geometric trial's own link test against the true mesh (`probe.links_clear`) already
refuses a pose whose links pass through the object, which a real link would have
pushed. Gravity is off (the search holds the object; `hold` applies its own load).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from scenes.scene import FINGERS, HAND_XML, dls_ik, hand_info

TIP_RADIUS = 0.0065
"""Radius of the rounded fingertip (m): the distal capsule's end cap in `hand.xml`."""
DISTAL_LENGTH = 0.025
"""From the DIP joint to the fingertip sphere's centre along the distal link (m)."""
TIP_BODIES = tuple(f"{f}_tip" for f in FINGERS)
CENTRE_SITES = tuple(f"centre_{f}" for f in FINGERS)
"""The load cells' sites, at the fingertip spheres' centres; IK places these."""
FORCE_SENSORS = tuple(f"force_{f}" for f in FINGERS)
TORQUE_SENSORS = tuple(f"torque_{f}" for f in FINGERS)
OBJECT_BODY = "object"

TIMESTEP = 0.004
"""s. Long enough that a probe at 50 mm/s is under a hundred steps, short enough for
contacts as stiff as `CONTACT_TIME` (MuJoCo keeps a contact stable down to a time
constant of two steps) and for the servo (KP on the joints' inertia: ω dt = 0.28)."""
KP = 5.0
"""Servo stiffness (N m/rad): about 500 N/m at the fingertip (links ~0.1 m), so the
unit press is a few millimetres of setpoint, not centimetres."""
KV = 0.09
"""Servo damping (N m s/rad): with the joints' own 0.05, critical for KP on each joint's
inertia (1.05e-3 kg m², mostly armature), 2 √(KP I) = 0.145. Measured
(`bench/physics_servo.py`): a 0.2 rad jump of every setpoint is within 1% in 18 steps,
overshooting by 0.6%."""
CONTACT_TIME = 2 * TIMESTEP
"""s. The fingertips' contact time constant (solref), the stiffest MuJoCo keeps stable
at this timestep. Measured (`bench/physics_servo.py`): the unit press pushes with
0.92 N and sinks the tip 0.10 mm into the surface, against 0.68 N and 0.40 mm at
MuJoCo's default 0.02 s."""
SOLVER_ITERATIONS = 8
"""Newton iterations of the constraint solver: a few contacts need few."""
CONDIM = 4
"""Each fingertip contact is a soft finger (normal force, two of friction, torsion about
the normal): the contact `hgjax.trial.physics.contact_from_wrench` reads. With point
contacts (3) a two-finger grasp cannot resist a moment about the line through its
contacts, and a box pinched a few millimetres off its centre swings about that line
under a push at its centre (`hgjax.trial.physics.hold`)."""
IMPRATIO = 10.0
"""Friction's constraint impedance over the normal's, with elliptic cones: MuJoCo's
advice against slip in grasping ("impratio", MuJoCo's XML reference). At the default 1
the squeezed box crept 2-3 mm in 0.4 s under the hold test's 0.5 N push, a third of
what friction could bear; at 10 it moves 0.2-0.4 mm and stops
(`bench/physics_hold.py`)."""

CONTACT_BIT = 2
"""A fingertip's contype and a piece's conaffinity: they meet, and nothing else does
(a fingertip has no conaffinity, a piece no contype)."""


def hand_spec() -> mujoco.MjSpec:
    """`hand.xml` with a load-cell fingertip on each distal link, no collisions elsewhere."""
    spec = mujoco.MjSpec.from_file(str(HAND_XML))
    for geom in spec.geoms:
        geom.contype = geom.conaffinity = 0
    for f, tip, site, force, torque in zip(
        FINGERS, TIP_BODIES, CENTRE_SITES, FORCE_SENSORS, TORQUE_SENSORS, strict=True
    ):
        distal = spec.body(f"{f}_distal")
        body = distal.add_body(name=tip, pos=[0.0, 0.0, -DISTAL_LENGTH])
        body.add_geom(
            name=tip,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[TIP_RADIUS, 0, 0],
            contype=CONTACT_BIT,
            conaffinity=0,
            condim=CONDIM,
            solref=[CONTACT_TIME, 1.0],
            material="skin",
        )
        body.add_site(name=site, size=[0.001, 0, 0])
        spec.add_sensor(
            name=force,
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site,
        )
        spec.add_sensor(
            name=torque,
            type=mujoco.mjtSensor.mjSENS_TORQUE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site,
        )
    return spec


def centre_hand_model() -> mujoco.MjModel:
    """The hand alone (8 hinges, no object) with the centre sites, for IK."""
    return hand_spec().compile()


def centre_ik(q0, targets) -> np.ndarray:
    """Joint angles (nq,) that put the fingertip spheres' centres on `targets` (k, 3), m:
    MuJoCo C damped least squares (`scene.dls_ik`, 50 iterations) from q0 (nq,)."""
    m = centre_hand_model()
    centres = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in CENTRE_SITES]
    info = dataclasses.replace(hand_info(m), tip_site=np.array(centres))
    return dls_ik(m, mujoco.MjData(m), info, q0, np.asarray(targets), 50, 1e-3)


def physics_model(pieces, *, max_contact_points: int = 8) -> mujoco.MjModel:
    """The servoed, sensing hand and a free object made of convex `pieces`.

    Args:
      pieces: a list of (V, 3) float arrays, each one convex piece's vertices in the
        object's frame (m); MuJoCo takes each piece's convex hull.
      max_contact_points: the most contacts MJX keeps per step (its `max_contact_points`
        numeric): two fingertips need a handful, and every pair beyond them is work.

    Returns the MuJoCo model: joints 0–7 the hand's hinges (the order of `hand.xml`),
    then the object's free joint; one position actuator per hinge.
    """
    spec = hand_spec()
    spec.option.timestep = TIMESTEP
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.ls_iterations = SOLVER_ITERATIONS
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    for joint in spec.joints:
        spec.add_actuator(
            name=joint.name,
            target=joint.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[KP] + [0.0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            biasprm=[0.0, -KP, -KV] + [0.0] * 7,
        )
    body = spec.worldbody.add_body(name=OBJECT_BODY)
    body.add_freejoint(name=OBJECT_BODY)
    for i, v in enumerate(pieces):
        v = np.asarray(v, np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise ValueError(f"piece {i}: vertices must be (V >= 4, 3), not {v.shape}")
        spec.add_mesh(name=f"piece{i}", uservert=v.ravel().tolist())
        body.add_geom(
            name=f"piece{i}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"piece{i}",
            material="object",
            contype=0,
            conaffinity=CONTACT_BIT,
            condim=CONDIM,
        )
    spec.add_numeric(name="max_contact_points", data=[float(max_contact_points)])
    return spec.compile()
