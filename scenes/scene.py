"""Scenes: the two-finger hand of `scenes/hand.xml` plus one object mesh on a mocap body.

The hand alone is what the rollout's kinematics need (it is the same for every
object, so one compiled rollout serves them all); the object reaches the rollout as
triangle arrays and a per-trial pose. The full MuJoCo model, with the object as a mesh
geom on a mocap body, serves MuJoCo C (the serial reference) and `mjx.ray`.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from hgjax.trial.geometry import Triangles
from scenes.triangles import triangles_from_mesh

HAND_XML = Path(__file__).resolve().parent / "hand.xml"

FINGERS = ("r", "l")
"""Finger prefixes in the order of every (k, ...) array: right (x > 0), left (x < 0)."""
TIP_SITES = tuple(f"tip_{f}" for f in FINGERS)
LINK_BODIES = tuple(tuple(f"{f}_{b}" for b in ("proximal", "middle", "distal")) for f in FINGERS)
DOFS_PER_FINGER = 4
OBJECT_GROUP = 1
"""Geom group of the object, so `mj_ray` can be told to see it alone."""

OPEN_TIP = np.array([0.07, 0.0003, 0.0045])
"""Right fingertip in the open hand (m); the left one is its mirror image in x. The hand
closes by moving each fingertip in a straight line from here toward the other, 4.5 mm
above the object's rest position, its distal link held along the line (IK on the
finger's redundant DoF), so the tip leads and meets the object before any link. That
height and the held axis let both tips reach every study object at every orientation
(checked on a 2.5° grid over −5…95°, also with the object ±1.5 mm higher or lower).
The 0.3 mm offset in y keeps the fingertips off the objects' mirror plane y = 0, where
mesh edges lie and a ray could graze an edge exactly (measure zero, but the study's
symmetric poses sit right on it and MuJoCo's mj_ray then misses where the JAX caster,
with its edge slack, hits)."""
APPROACH_STAGES = 4
"""Waypoints of the staged IK that follows the closing line to the first touch."""
_OPEN_GUESS = np.deg2rad([0.0, -20.0, 60.0, 60.0])


def dls_ik(m, d, info, q0, targets, iterations: int, damping: float, pitch=None, weight=0.0):
    """MuJoCo C damped least squares of the fingertips onto `targets` (k, 3), from q0.

    Each iteration: `mj_kinematics`, `mj_comPos`, then per finger `mj_jac` at its tip
    and the step Jᵀ (J Jᵀ + damping² I)⁻¹ e on that finger's 4 DoFs; q is clamped to the
    joint limits. With `pitch` (rad), a row of `weight` m/rad also holds each finger's
    distal flexion (MCP + PIP + DIP) there. The JAX rollout's `kinematics.ik` is the
    same iteration in MJX. Returns q (nq,); `d` is left at the last iteration's start.
    """
    q = np.array(q0, float)
    n = DOFS_PER_FINGER
    jacp = np.zeros((3, m.nv))
    for _ in range(iterations):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        dq = np.zeros_like(q)
        for i in range(len(info.tip_site)):
            tip = d.site_xpos[info.tip_site[i]].copy()
            mujoco.mj_jac(m, d, jacp, None, tip, info.distal_body[i])
            J, e = jacp[:, i * n : (i + 1) * n], targets[i] - tip
            if pitch is not None:
                J = np.vstack([J, weight * np.array([0.0, 1.0, 1.0, 1.0])])
                e = np.append(e, weight * (pitch - q[i * n + 1 : (i + 1) * n].sum()))
            A = J @ J.T + damping**2 * np.eye(len(J))
            dq[i * n : (i + 1) * n] = J.T @ np.linalg.solve(A, e)
        q = np.clip(q + dq, info.lower, info.upper)
    return q


@functools.cache
def open_pose() -> np.ndarray:
    """Joint angles (nq,) of the open hand: IK of `OPEN_TIP` for each finger (MuJoCo C)."""
    m = hand_model()
    targets = np.array([OPEN_TIP * [1 - 2 * i, 1, 1] for i in range(len(FINGERS))])
    q0 = np.tile(_OPEN_GUESS, len(FINGERS))
    return dls_ik(m, mujoco.MjData(m), hand_info(m), q0, targets, iterations=50, damping=1e-3)


@functools.cache
def open_points() -> np.ndarray:
    """Each finger's MCP, PIP, DIP and tip (k, 4, 3) in the open hand (MuJoCo C), m."""
    m = hand_model()
    d = mujoco.MjData(m)
    info = hand_info(m)
    d.qpos[:] = open_pose()
    mujoco.mj_kinematics(m, d)
    return link_points(d, info)


def link_points(d: mujoco.MjData, info: HandInfo) -> np.ndarray:
    """MCP, PIP, DIP and tip (k, 4, 3) of each finger from MuJoCo C kinematics in d, m."""
    return np.concatenate([d.xpos[info.link_body], d.site_xpos[info.tip_site][:, None]], axis=1)


@functools.cache
def hand_model() -> mujoco.MjModel:
    """The hand alone: 8 hinge DoFs; q = 0 is straight fingers (see `open_pose`)."""
    return mujoco.MjModel.from_xml_path(str(HAND_XML))


@dataclasses.dataclass(frozen=True)
class HandInfo:
    """Ids and limits of the hand that the rollout and the reference both use."""

    tip_site: np.ndarray  # (k,) site ids of the fingertips
    link_body: np.ndarray  # (k, 3) body ids of proximal, middle, distal links
    distal_body: np.ndarray  # (k,) body carrying each tip site
    joint: np.ndarray  # (k, DOFS_PER_FINGER) each finger's joint ids, in dof order
    lower: np.ndarray  # (nq,) joint lower limits, rad
    upper: np.ndarray  # (nq,) joint upper limits, rad


def hand_info(model: mujoco.MjModel) -> HandInfo:
    site = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
    body = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    links = np.array([[body(b) for b in bodies] for bodies in LINK_BODIES], np.int32)
    hinge = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    if not hinge.all() or model.nv != len(FINGERS) * DOFS_PER_FINGER:
        raise ValueError(f"the hand must have {DOFS_PER_FINGER} hinges per finger")
    return HandInfo(
        tip_site=np.array([site(s) for s in TIP_SITES], np.int32),
        link_body=links,
        distal_body=links[:, 2].copy(),
        joint=np.argsort(model.jnt_dofadr).astype(np.int32).reshape(len(FINGERS), -1),
        lower=model.jnt_range[hinge, 0].copy(),
        upper=model.jnt_range[hinge, 1].copy(),
    )


@dataclasses.dataclass(frozen=True)
class Scene:
    """A hand and an object, ready for MuJoCo C, MJX and the rollout."""

    label: str  # object name, or a mesh file's stem
    scale: float
    mesh: trimesh.Trimesh  # the object in its own frame, m
    model: mujoco.MjModel  # hand + object mesh geom on the mocap body "object"

    def triangles(self, pad_to: int | None = None, dtype=np.float32) -> Triangles:
        return triangles_from_mesh(self.mesh.vertices, self.mesh.faces, pad_to, dtype)


def scene_model(mesh: trimesh.Trimesh) -> mujoco.MjModel:
    """The hand with `mesh` on a mocap body named "object" (pose set per trial)."""
    spec = mujoco.MjSpec.from_file(str(HAND_XML))
    spec.add_mesh(
        name="object",
        uservert=np.asarray(mesh.vertices, np.float64).ravel().tolist(),
        userface=np.asarray(mesh.faces, np.int32).ravel().tolist(),
    )
    body = spec.worldbody.add_body(name="object", mocap=True)
    body.add_geom(
        name="object",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname="object",
        material="object",
        group=OBJECT_GROUP,
        contype=0,
        conaffinity=0,
    )
    return spec.compile()


@functools.cache
def build_scene(spec: str, scale: float = 1.0) -> Scene:
    """The scene for an object name or mesh path at a scale (cached per process)."""
    from scenes.objects import load_object, object_label

    mesh = load_object(spec, scale)
    return Scene(label=object_label(spec), scale=float(scale), mesh=mesh, model=scene_model(mesh))
