"""Exact ray–triangle casting against an object's true mesh, held as arrays.

MJX's collision contacts use a mesh's convex hull, which would erase every concavity
this project studies, so touches are found by intersecting a fingertip's path with the
actual triangles (Möller–Trumbore). `mjx.ray` does the same brute-force test but gives
back neither the face nor its normal; here the triangles are data, not model constants,
so one compiled rollout serves every object and scale padded to the same size. The
arrays are built on the host (`scenes.triangles`); this module only casts.

A cast either tests every triangle (`cast_brute`) or, with `clustered` (the model's
choice, made on the host per device), goes through clusters: the triangles are stored
in clusters of `CLUSTER` neighbours with padded bounding boxes; a ray is tested against
every box, then against the triangles of the `NEAREST_CLUSTERS` boxes it enters first.
That answer is exact whenever the ray enters no more boxes, or its hit comes before the
next box's entry; the few rays of a batch for which neither holds are cast again
against every triangle, so the answer is always what `cast_brute` gives, face and
tie-break included.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

CLUSTER = 32
"""Triangles per cluster of the two-level cast."""
NEAREST_CLUSTERS = 4
"""Clusters whose triangles a ray tests: those whose boxes it enters first (a ray they
leave open is cast again against every triangle). On the 2-core CPU's lane pool of
concave-cube trials 4 ran 1.08–1.22× faster than 8, and 1.1–1.6× faster than 6, 3 or 2;
with the block read of `_cast_clusters`, the study's trials 1.5–1.7× faster than with 8
(PERFORMANCE.md v23)."""
BOX_MARGIN = 1e-5
"""Padding of each cluster's box (m): far above the rounding of a hit point (~1e-8 m) and
of the caster's barycentric slack (1e-5 of an edge), so a box holds every hit."""


class Triangles(NamedTuple):
    """An object's mesh in its own frame, as arrays: T = K · CLUSTER triangles stored
    cluster by cluster (cluster j holds rows j·CLUSTER … (j+1)·CLUSTER − 1), padded with
    degenerate ones, which no ray hits."""

    v0: jnp.ndarray  # (T, 3) first vertex, m
    e1: jnp.ndarray  # (T, 3) v1 − v0, m
    e2: jnp.ndarray  # (T, 3) v2 − v0, m
    normal: jnp.ndarray  # (T, 3) unit outward face normal (0 for padding)
    face: jnp.ndarray  # (T,) int32 the row's face in the mesh (−1 for padding)
    lo: jnp.ndarray  # (K, 3) lower corner of each cluster's padded box (+inf: empty)
    hi: jnp.ndarray  # (K, 3) upper corner (−inf: empty)


class Hit(NamedTuple):
    """The first hit of each ray (R rays)."""

    hit: jnp.ndarray  # (R,) bool, a triangle was hit within the ray's length
    dist: jnp.ndarray  # (R,) distance along the unit direction, m (the length where no hit)
    face: jnp.ndarray  # (R,) int32 index of the hit triangle (-1 where no hit)
    normal: jnp.ndarray  # (R, 3) outward normal of the hit triangle (0 where no hit)


def _nearest_one_pass(t, index):
    """Per row of t (R, M): the smallest t and the lowest `index` (R, M) attaining it, in
    one pass (a variadic reduce; what GPUs run best)."""

    def nearer(a, b):
        (ta, ia), (tb, ib) = a, b
        b_first = (tb < ta) | ((tb == ta) & (ib < ia))
        return jnp.where(b_first, tb, ta), jnp.where(b_first, ib, ia)

    init = (jnp.array(jnp.inf, t.dtype), jnp.int32(np.iinfo(np.int32).max))
    return jax.lax.reduce((t, index), init, nearer, (1,))


def _nearest_two_pass(t, index):
    """`_nearest_one_pass` as a min, then the lowest index attaining it: XLA:CPU runs a
    variadic reduce several times slower, and miscompiled a fused argmin here."""
    dist = jnp.min(t, axis=1)
    big = np.iinfo(np.int32).max
    return dist, jnp.min(jnp.where(t == dist[:, None], index, big), axis=1)


def _nearest(t, index):
    return jax.lax.platform_dependent(t, index, cpu=_nearest_two_pass, default=_nearest_one_pass)


def _hit_distances(v0, e1, e2, origin, direction, length):
    """Möller–Trumbore: distance along each ray to each triangle, inf where missed.

    Triangles (…, M) per component broadcast against rays (R, 1): v0, e1, e2 are
    3-tuples of (1, T) arrays (every ray, every triangle) or (R, M) (each ray its own).
    """
    # Written per component: clearer to XLA than (R, T, 3) broadcasts, which XLA:CPU
    # fused into wrong answers at R >= 32 (jaxlib 0.10).
    dx, dy, dz = (direction[:, i, None] for i in range(3))  # (R, 1)
    ax, ay, az = e1
    bx, by, bz = e2
    sx, sy, sz = (origin[:, i, None] - v0[i] for i in range(3))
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
    return jnp.where(valid, t, jnp.inf)


def _first_hit(objects: Triangles, obj, dist, row, length) -> Hit:
    """The `Hit` of each ray from its nearest distance and the row of `objects[obj]` hit
    there."""
    hit = jnp.isfinite(dist)
    row = jnp.where(hit, row, 0)
    return Hit(
        hit=hit,
        dist=jnp.where(hit, dist, length),
        face=jnp.where(hit, objects.face[obj, row], -1).astype(jnp.int32),
        normal=jnp.where(hit[:, None], objects.normal[obj, row], 0.0),
    )


def _one(tris: Triangles) -> Triangles:
    """A mesh as a stack of one (its arrays (1, T, ...))."""
    return jax.tree.map(lambda a: a[None], tris)


def cast_brute(tris: Triangles, origin, direction, length) -> Hit:
    """`cast` by testing every triangle: the reference of `cast`, and its fallback."""
    return _cast_brute(_one(tris), 0, origin, direction, length)


def _cast_brute(objects: Triangles, obj, origin, direction, length) -> Hit:
    split = lambda a: tuple(a[obj, None, :, i] for i in range(3))  # noqa: E731  (1, T) each
    v0, e1, e2 = split(objects.v0), split(objects.e1), split(objects.e2)
    t = _hit_distances(v0, e1, e2, origin, direction, length)
    index = jax.lax.broadcasted_iota(jnp.int32, t.shape, 1)
    return _first_hit(objects, obj, *_nearest(t, index), length)


def _cast_clusters(
    objects: Triangles, obj, origin, direction, length, nearest: int = NEAREST_CLUSTERS
):
    """`cast` against `objects[obj]` from the triangles of the `nearest` clusters each ray
    enters first, and whether that is exact: the ray enters no other cluster's box, or
    hits before it. Only those boxes and triangles of the stack are read."""
    lo, hi = objects.lo[obj], objects.hi[obj]  # (K, 3)
    # Slab test of every ray (R) against every box (K); a zero direction component gets
    # a huge finite inverse, so a ray in a box's plane counts as inside it (conservative).
    tiny = jnp.finfo(direction.dtype).tiny
    inv = 1.0 / jnp.where(jnp.abs(direction) > tiny, direction, tiny)
    near = jnp.full(origin.shape[:1] + lo.shape[:1], -jnp.inf, origin.dtype)
    far = jnp.full_like(near, jnp.inf)
    for i in range(3):
        t1 = (lo[None, :, i] - origin[:, i, None]) * inv[:, i, None]
        t2 = (hi[None, :, i] - origin[:, i, None]) * inv[:, i, None]
        near, far = jnp.maximum(near, jnp.minimum(t1, t2)), jnp.minimum(far, jnp.maximum(t1, t2))
    near = jnp.maximum(near, 0.0)
    filled = jnp.all(lo <= hi, axis=1)[None]
    enters = filled & (near <= far) & (near <= length[:, None])
    entry = jnp.where(enters, near, jnp.inf)  # (R, K)
    # The `nearest` first boxes by repeated min: XLA:CPU runs top_k as a full sort,
    # which cost more than the whole brute-force cast.
    iota = jnp.arange(entry.shape[1], dtype=jnp.int32)
    which = []
    for _ in range(min(nearest, entry.shape[1])):
        first = jnp.min(entry, axis=1, keepdims=True)
        which.append(jnp.min(jnp.where(entry == first, iota, entry.shape[1]), axis=1))
        entry = jnp.where(iota == which[-1][:, None], jnp.inf, entry)
    # The rows of those clusters (R, nearest · CLUSTER). A listed box the ray does not
    # enter (it enters fewer than `nearest`) only adds real triangles to test.
    g = objects.v0.shape[1] // objects.lo.shape[1]
    which = jnp.minimum(jnp.stack(which, axis=1), entry.shape[1] - 1)
    row = (which[:, :, None] * g + jnp.arange(g, dtype=jnp.int32)).reshape(origin.shape[0], -1)

    def pick(a):  # each cluster's rows read as one block, then split by component
        blocks = a.reshape(a.shape[0], -1, g, 3)[obj, which]  # (R, nearest, g, 3)
        rows = blocks.reshape(origin.shape[0], -1, 3)
        return tuple(rows[..., i] for i in range(3))  # (R, M) each

    v0, e1, e2 = pick(objects.v0), pick(objects.e1), pick(objects.e2)
    t = _hit_distances(v0, e1, e2, origin, direction, length)
    dist, row = _nearest(t, row)
    beyond = jnp.min(entry, axis=1)  # the first entry into a box not tested
    exact = ~jnp.isfinite(beyond) | (dist < beyond)
    return _first_hit(objects, obj, dist, row, length), exact


FALLBACK_SHARE = 32
"""A batch casts the rays the clusters leave open again against every triangle, up to
one in this many of its rays at a time (at least 8), as many times as it takes."""


def cast(
    tris: Triangles,
    origin: jnp.ndarray,
    direction: jnp.ndarray,
    length: jnp.ndarray,
    clustered: bool = True,
) -> Hit:
    """First intersection of each segment origin + t·direction, 0 < t <= length.

    Both faces of a triangle count (a ray from inside the object hits its wall); on a
    tie, the triangle stored first. `cast_clustered` if `clustered`, else `cast_brute`:
    the same answer either way, at a different cost.

    Args:
      tris: the mesh (T triangles) in the same frame as the rays.
      origin: (R, 3) m. direction: (R, 3) unit. length: (R,) m.
      clustered: static; through the clusters, or every ray against every triangle.
    """
    return cast_in(_one(tris), 0, origin, direction, length, clustered)


def cast_in(objects: Triangles, obj, origin, direction, length, clustered: bool = True) -> Hit:
    """`cast` against the mesh `obj` (an index) of a stack of meshes `objects` (O, T, ...).

    Under `vmap` with `obj` batched and the stack not, each lane reads only what its
    cast needs of its mesh; `cast(objects[obj], ...)` would copy the whole mesh per lane
    first (on the 2-core CPU a lane pool of four objects ran 24% longer than of one).
    """
    return (cast_clustered if clustered else _cast_brute)(objects, obj, origin, direction, length)


@jax.custom_batching.custom_vmap
def cast_clustered(objects: Triangles, obj, origin, direction, length) -> Hit:
    """`cast_in` through the clusters (see the module's docstring); equal to the brute force."""
    hit, exact = _cast_clusters(objects, obj, origin, direction, length)
    return jax.lax.cond(
        jnp.all(exact), lambda: hit, lambda: _cast_brute(objects, obj, origin, direction, length)
    )


@cast_clustered.def_vmap
def _cast_batched(size, batched, objects, obj, origin, direction, length):
    """`cast_clustered` over a batch (of trials): the rays the clusters leave open,
    across the whole batch, and only those, get the brute-force cast."""
    mesh_axes = jax.tree.map(lambda b: 0 if b else None, batched[0])
    obj = obj if batched[1] else jnp.broadcast_to(obj, (size,))
    ray = [
        a if b else jnp.broadcast_to(a, (size,) + a.shape)
        for a, b in zip((origin, direction, length), batched[2:], strict=True)
    ]
    lanes = (mesh_axes, 0, 0, 0, 0)
    hit, exact = jax.vmap(_cast_clusters, in_axes=lanes)(objects, obj, *ray)
    room = min(exact.size, max(8, exact.size // FALLBACK_SHARE))
    one = lambda m, i, o, d, n: _cast_brute(m, i, o[None], d[None], n[None])  # noqa: E731

    def redo(carry):
        """The first `room` open rays (filled up with ray 0 of lane 0, which the brute
        force then merely casts again), cast against every triangle."""
        hit, open_rays = carry
        (idx,) = jnp.nonzero(open_rays.ravel(), size=room, fill_value=0)
        lane, r = idx // exact.shape[1], idx % exact.shape[1]
        mesh = jax.tree.map(lambda a, ax: a if ax is None else a[lane], objects, mesh_axes)
        rays = (a[lane, r] for a in ray)
        again = jax.vmap(one, in_axes=lanes)(mesh, obj[lane], *rays)
        hit = jax.tree.map(lambda h, x: h.at[lane, r].set(x[:, 0]), hit, again)
        return hit, open_rays.at[lane, r].set(False)

    out, _ = jax.lax.while_loop(lambda c: jnp.any(c[1]), redo, (hit, ~exact))
    return out, jax.tree.map(lambda _: True, out)


def cast_world(
    tris: Triangles,
    rot: jnp.ndarray,
    pos: jnp.ndarray,
    origin,
    direction,
    length,
    clustered: bool = True,
) -> Hit:
    """`cast` for rays in the world frame against a mesh posed at (rot (3,3), pos (3,)).

    The rays move into the object's frame (two vectors each) rather than the mesh into
    the world (T triangles); normals come back in the world frame.
    """
    return cast_world_in(_one(tris), 0, rot, pos, origin, direction, length, clustered)


def cast_world_in(
    objects: Triangles, obj, rot, pos, origin, direction, length, clustered: bool = True
) -> Hit:
    """`cast_world` against the mesh `obj` of the stack `objects` (see `cast_in`)."""
    local = cast_in(objects, obj, (origin - pos) @ rot, direction @ rot, length, clustered)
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
