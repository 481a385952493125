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

from hgjax.geometry import Triangles, triangles_from_mesh

HAND_XML = Path(__file__).resolve().parent.parent / "scenes" / "hand.xml"

FINGERS = ("r", "l")
"""Finger prefixes in the order of every (k, ...) array: right (x > 0), left (x < 0)."""
TIP_SITES = tuple(f"tip_{f}" for f in FINGERS)
LINK_BODIES = tuple(tuple(f"{f}_{b}" for b in ("proximal", "middle", "distal")) for f in FINGERS)
DOFS_PER_FINGER = 4
OBJECT_GROUP = 1
"""Geom group of the object, so `mj_ray` can be told to see it alone."""

OPEN_POSE = np.deg2rad([0.0, -30.0, 20.0, 50.0])
"""One finger's joint angles (abduction, MCP, PIP, DIP) in the open hand: knuckle bent
back, fingertip curled in, so the tip starts wide of every object and closes level."""
CLOSE_DELTA = np.deg2rad([0.0, 50.0, 15.0, 0.0])
"""The closing motion is q(t) = OPEN_POSE + t·CLOSE_DELTA, t in [0, 1]: mostly MCP flexion;
the tip crosses x = 30 mm near z = −9 mm and x = 12 mm near z = +5 mm."""


@functools.cache
def hand_model() -> mujoco.MjModel:
    """The hand alone: 8 hinge DoFs, q = 0 is the open hand."""
    return mujoco.MjModel.from_xml_path(str(HAND_XML))


@dataclasses.dataclass(frozen=True)
class HandInfo:
    """Ids and limits of the hand that the rollout and the reference both use."""

    tip_site: np.ndarray  # (k,) site ids of the fingertips
    link_body: np.ndarray  # (k, 3) body ids of proximal, middle, distal links
    distal_body: np.ndarray  # (k,) body carrying each tip site
    lower: np.ndarray  # (nq,) joint lower limits, rad
    upper: np.ndarray  # (nq,) joint upper limits, rad


def hand_info(model: mujoco.MjModel) -> HandInfo:
    site = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
    body = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    links = np.array([[body(b) for b in bodies] for bodies in LINK_BODIES], np.int32)
    hinge = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    return HandInfo(
        tip_site=np.array([site(s) for s in TIP_SITES], np.int32),
        link_body=links,
        distal_body=links[:, 2].copy(),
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
