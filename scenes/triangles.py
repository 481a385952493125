"""An object's mesh as the arrays the caster reads (`hgjax.trial.geometry.Triangles`).

Host-side, NumPy, done once per object: each face's vertex and edges in the precision
the casts will see, the faces reordered into clusters of `CLUSTER` neighbours (a median
split of their centroids) with a padded bounding box each, padding with zero-area
triangles up to a shared count, and the stack of a sweep's objects.
"""

from __future__ import annotations

import jax
import numpy as np

from hgjax.trial.geometry import BOX_MARGIN, CLUSTER, Triangles

TRIANGLE_BUCKET = 512
"""Triangle counts are padded up to a multiple of this, so similar meshes share a program."""


def padded(triangles: int) -> int:
    """A triangle count rounded up to a multiple of `TRIANGLE_BUCKET`."""
    return -(-triangles // TRIANGLE_BUCKET) * TRIANGLE_BUCKET


def clusters(v0, e1, e2, size: int = CLUSTER) -> np.ndarray:
    """Clusters of `size` neighbouring triangles: (K, size) face ids, −1 where a cluster
    is not full, K = len(v0) / size rounded up. Zero-area triangles (never hit) are left
    out. Each split halves a set of clusters along the longest extent of its triangles'
    centroids, at a multiple of `size`, so every cluster but the last of a split is full.
    """
    v0, e1, e2 = (np.asarray(a, np.float64) for a in (v0, e1, e2))
    k = -(-len(v0) // size)
    real = np.flatnonzero(np.linalg.norm(np.cross(e1, e2), axis=1) > 0)
    centroid = v0 + (e1 + e2) / 3

    def split(ids, n):
        if n <= 1:
            return [ids]
        c = centroid[ids]
        order = ids[np.argsort(c[:, np.argmax(c.max(0) - c.min(0))], kind="stable")]
        cut = (n // 2) * size
        return split(order[:cut], n // 2) + split(order[cut:], n - n // 2)

    table = np.full((k, size), -1, np.int32)
    for i, ids in enumerate(split(real, -(-len(real) // size)) if len(real) else []):
        table[i, : len(ids)] = ids
    return table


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
    arrays = [np.asarray(a, dtype) for a in arrays]  # the rounded values casts will see
    face = clusters(*arrays[:3], CLUSTER).ravel()
    rows = [np.where(face[:, None] >= 0, a[np.maximum(face, 0)], 0) for a in arrays]
    v0, e1, e2 = (r.astype(np.float64).reshape(-1, CLUSTER, 3) for r in rows[:3])
    corners = np.concatenate([v0, v0 + e1, v0 + e2], axis=1)  # (K, 3·CLUSTER, 3)
    filled = (face >= 0).reshape(-1, CLUSTER)
    mask = np.concatenate([filled] * 3, axis=1)[..., None]
    lo = np.where(mask, corners, np.inf).min(1) - BOX_MARGIN
    hi = np.where(mask, corners, -np.inf).max(1) + BOX_MARGIN
    # device_put casts on the host (float64 to float32 without x64); jnp.asarray would
    # compile an XLA program for each cast.
    return jax.device_put(
        Triangles(*rows, face=face, lo=np.asarray(lo, dtype), hi=np.asarray(hi, dtype))
    )


def stack(meshes) -> Triangles:
    """Several meshes of one padded triangle count as one `Triangles` of arrays
    (O, T, ...): what the rollout takes, each trial picking its object by index. Stacked
    by NumPy and put on the device once: `jnp.stack` would compile an XLA program per
    array (with the casts above, 0.6 s of the study's start on the 2-core CPU)."""
    counts = {m.v0.shape[0] for m in meshes}
    if len(counts) != 1:
        raise ValueError(f"meshes must be padded to one triangle count, got {sorted(counts)}")
    return jax.device_put(jax.tree.map(lambda *a: np.stack(a), *meshes))
