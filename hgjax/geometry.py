"""Exact ray–triangle casting against an object's true mesh, held as arrays.

MJX's collision contacts use a mesh's convex hull, which would erase every concavity
this project studies, so touches are found by intersecting a fingertip's path with the
actual triangles (Möller–Trumbore). `mjx.ray` does the same brute-force test but gives
back neither the face nor its normal; here the triangles are data, not model constants,
so one compiled rollout serves every object and scale padded to the same size.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Triangles(NamedTuple):
    """An object's mesh in its own frame, as arrays (T triangles, padded ones degenerate)."""

    v0: jnp.ndarray  # (T, 3) first vertex, m
    e1: jnp.ndarray  # (T, 3) v1 − v0, m
    e2: jnp.ndarray  # (T, 3) v2 − v0, m
    normal: jnp.ndarray  # (T, 3) unit outward face normal


def triangles_from_mesh(vertices, faces, pad_to: int | None = None, dtype=np.float32) -> Triangles:
    """Triangle arrays from a mesh, padded with zero-area triangles that no ray hits.

    Args:
      vertices: (V, 3) m. faces: (T, 3) vertex indices, wound outward (counter-clockwise).
      pad_to: total triangle count after padding (>= T); None keeps T.
    """
    v = np.asarray(vertices, np.float64)[np.asarray(faces)]
    v0, e1, e2 = v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    cross = np.cross(e1, e2)
    norm = np.linalg.norm(cross, axis=1, keepdims=True)
    # A zero-area triangle (no ray can hit it) gets a zero normal rather than NaN.
    normal = np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)
    arrays = [v0, e1, e2, normal]
    if pad_to is not None:
        if pad_to < len(v0):
            raise ValueError(f"pad_to={pad_to} is below the mesh's {len(v0)} triangles")
        arrays = [np.concatenate([a, np.zeros((pad_to - len(a), 3))]) for a in arrays]
    return Triangles(*(jnp.asarray(a, dtype) for a in arrays))


def stack(meshes) -> Triangles:
    """Several meshes of one padded triangle count as one `Triangles` of arrays
    (O, T, ...): what the rollout takes, each trial picking its object by index."""
    counts = {m.v0.shape[0] for m in meshes}
    if len(counts) != 1:
        raise ValueError(f"meshes must be padded to one triangle count, got {sorted(counts)}")
    return jax.tree.map(lambda *a: jnp.stack(a), *meshes)


class Hit(NamedTuple):
    """The first hit of each ray (R rays)."""

    hit: jnp.ndarray  # (R,) bool, a triangle was hit within the ray's length
    dist: jnp.ndarray  # (R,) distance along the unit direction, m (the length where no hit)
    face: jnp.ndarray  # (R,) int32 index of the hit triangle (-1 where no hit)
    normal: jnp.ndarray  # (R, 3) outward normal of the hit triangle (0 where no hit)


def _nearest_one_pass(t):
    """Per row of t (R, T): the smallest t and the lowest index attaining it, in one pass
    over the triangles (a variadic reduce; what GPUs run best)."""

    def nearer(a, b):
        (ta, ia), (tb, ib) = a, b
        b_first = (tb < ta) | ((tb == ta) & (ib < ia))
        return jnp.where(b_first, tb, ta), jnp.where(b_first, ib, ia)

    index = jax.lax.broadcasted_iota(jnp.int32, t.shape, 1)
    init = (jnp.array(jnp.inf, t.dtype), jnp.int32(t.shape[1]))
    return jax.lax.reduce((t, index), init, nearer, (1,))


def _nearest_two_pass(t):
    """`_nearest_one_pass` as a min, then the first index attaining it: XLA:CPU runs a
    variadic reduce several times slower, and miscompiled a fused argmin here."""
    dist = jnp.min(t, axis=1)
    index = jnp.arange(t.shape[1], dtype=jnp.int32)
    return dist, jnp.min(jnp.where(t == dist[:, None], index, t.shape[1]), axis=1)


def cast(tris: Triangles, origin: jnp.ndarray, direction: jnp.ndarray, length: jnp.ndarray) -> Hit:
    """First intersection of each segment origin + t·direction, 0 < t <= length.

    Both faces of a triangle count (a ray from inside the object hits its wall).

    Args:
      tris: the mesh (T triangles) in the same frame as the rays.
      origin: (R, 3) m. direction: (R, 3) unit. length: (R,) m.
    """
    # Written per component on (R, T) arrays: clearer to XLA than (R, T, 3) broadcasts,
    # which XLA:CPU fused into wrong answers at R >= 32 (jaxlib 0.10).
    dx, dy, dz = (direction[:, i, None] for i in range(3))  # (R, 1)
    ax, ay, az = (tris.e1[None, :, i] for i in range(3))  # (1, T)
    bx, by, bz = (tris.e2[None, :, i] for i in range(3))
    sx, sy, sz = (origin[:, i, None] - tris.v0[None, :, i] for i in range(3))  # (R, T)
    px, py, pz = dy * bz - dz * by, dz * bx - dx * bz, dx * by - dy * bx  # d × e2
    det = ax * px + ay * py + az * pz
    ok = jnp.abs(det) > 1e-14
    inv = jnp.where(ok, 1.0 / jnp.where(ok, det, 1.0), 0.0)
    u = (sx * px + sy * py + sz * pz) * inv
    qx, qy, qz = sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax  # s × e1
    v = (dx * qx + dy * qy + dz * qz) * inv
    t = (bx * qx + by * qy + bz * qz) * inv
    # Barycentric slack: a ray through an edge must hit one of its two triangles even
    # after rounding (float32 rounding of u, v is ~1e-7 relative to the edge length).
    tol = 1e-5 if t.dtype == jnp.float32 else 1e-9
    valid = (
        ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t > 1e-9) & (t <= length[:, None])
    )
    t = jnp.where(valid, t, jnp.inf)
    dist, face = jax.lax.platform_dependent(t, cpu=_nearest_two_pass, default=_nearest_one_pass)
    hit = jnp.isfinite(dist)
    face = jnp.where(hit, face, 0)
    return Hit(
        hit=hit,
        dist=jnp.where(hit, dist, length),
        face=jnp.where(hit, face, -1).astype(jnp.int32),
        normal=jnp.where(hit[:, None], tris.normal[face], 0.0),
    )


def cast_world(
    tris: Triangles, rot: jnp.ndarray, pos: jnp.ndarray, origin, direction, length
) -> Hit:
    """`cast` for rays in the world frame against a mesh posed at (rot (3,3), pos (3,)).

    The rays move into the object's frame (two vectors each) rather than the mesh into
    the world (T triangles); normals come back in the world frame.
    """
    local = cast(tris, (origin - pos) @ rot, direction @ rot, length)
    return local._replace(normal=local.normal @ rot.T)


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion q = (w, x, y, z) (MuJoCo's order)."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


cast_jit = jax.jit(cast)
"""`cast`, compiled once per shape (what the tests and one-off casts use)."""
