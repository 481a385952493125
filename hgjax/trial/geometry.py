"""Exact ray–triangle casting against an object's true mesh, held as arrays.

MJX's collision contacts use a mesh's convex hull, which would erase every concavity
this project studies, so touches are found by intersecting a fingertip's path with the
actual triangles (Möller–Trumbore). `mjx.ray` does the same brute-force test but gives
back neither the face nor its normal; here the triangles are data, not model constants,
so one compiled rollout serves every object and scale padded to the same size. The
arrays are built on the host (`scenes.triangles`); this module only casts.

A cast either tests every triangle (`cast_brute`) or, with `clustered` (the model's
choice, made on the host per device), goes through clusters: the triangles are stored
in clusters of `CLUSTER` neighbours with padded bounding boxes; every ray is tested
against every box, and only the (ray, box) pairs where the ray enters a box, gathered
across all the rays of a call (a batch of trials included, through `custom_vmap`), test
that box's triangles. A box holds every hit of its triangles, so the answer is what
`cast_brute` gives, face and tie-break included; a ray that enters no box costs its slab
tests alone. The distances are those of the brute force's arithmetic, but XLA:CPU
contracts some of its products and sums into FMAs, differently in different loops, so
the two casts' distances may differ by a few ulps (the faces hit are the same).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

CLUSTER = 32
"""Triangles per cluster of the two-level cast."""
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
    """`cast` by testing every triangle: the reference of `cast`, and GPUs' cast."""
    return _cast_brute(_one(tris), 0, origin, direction, length)


def _cast_brute(objects: Triangles, obj, origin, direction, length) -> Hit:
    split = lambda a: tuple(a[obj, None, :, i] for i in range(3))  # noqa: E731  (1, T) each
    v0, e1, e2 = split(objects.v0), split(objects.e1), split(objects.e2)
    t = _hit_distances(v0, e1, e2, origin, direction, length)
    index = jax.lax.broadcasted_iota(jnp.int32, t.shape, 1)
    return _first_hit(objects, obj, *_nearest(t, index), length)


def _boxes_entered(objects: Triangles, obj, origin, direction, length):
    """Which cluster boxes each ray enters within its length: (R, K) bool, for rays (R, 3)
    against the boxes of their meshes `objects[obj]` (obj (R,) or a scalar).

    Slab test; a zero direction component gets a huge finite inverse, so a ray in a box's
    plane counts as inside it (conservative)."""
    lo, hi = objects.lo[obj], objects.hi[obj]  # (K, 3), or (R, K, 3) per ray
    if lo.ndim == 2:
        lo, hi = lo[None], hi[None]
    tiny = jnp.finfo(direction.dtype).tiny
    inv = 1.0 / jnp.where(jnp.abs(direction) > tiny, direction, tiny)
    near = jnp.full(origin.shape[:1] + lo.shape[1:2], -jnp.inf, origin.dtype)
    far = jnp.full_like(near, jnp.inf)
    for i in range(3):
        t1 = (lo[..., i] - origin[:, i, None]) * inv[:, i, None]
        t2 = (hi[..., i] - origin[:, i, None]) * inv[:, i, None]
        near, far = jnp.maximum(near, jnp.minimum(t1, t2)), jnp.minimum(far, jnp.maximum(t1, t2))
    near = jnp.maximum(near, 0.0)
    filled = jnp.all(lo <= hi, axis=-1)
    return filled & (near <= far) & (near <= length[:, None])


PAIRS_PER_RAY = 2
"""Room of one round of the clustered cast: this many (ray, box) pairs per ray (at least
`MIN_PAIRS`). A round tests that many boxes' triangles; a call whose rays enter more boxes
takes more rounds (rollout rays enter 1.3 boxes on average, two thirds of them none)."""
MIN_PAIRS = 16
WORD = 32
"""Boxes per bit word of a ray's entered set."""


def _select_bit(word, rank):
    """The position of the set bit of rank `rank` (0: the lowest) in each uint32 `word`
    (which has more than `rank` set bits): a binary search on population counts."""
    pos = jnp.zeros(word.shape, jnp.int32)
    rank = rank.astype(jnp.uint32)
    for width in (16, 8, 4, 2, 1):
        low = (word >> pos.astype(jnp.uint32)) & jnp.uint32((1 << width) - 1)
        count = jax.lax.population_count(low)
        up = rank >= count
        rank = jnp.where(up, rank - count, rank)
        pos = jnp.where(up, pos + width, pos)
    return pos


def _count_at_most(sorted_, p):
    """How many entries of the nondecreasing `sorted_` are <= each p: `searchsorted(...,
    side="right")` as an unrolled binary search (jnp's runs a while loop, one more loop
    for XLA to compile at every cast)."""
    lo = jnp.zeros(p.shape, jnp.int32)
    hi = jnp.full(p.shape, sorted_.shape[0], jnp.int32)
    for _ in range(int(sorted_.shape[0]).bit_length()):
        mid = (lo + hi) // 2
        up = sorted_[jnp.minimum(mid, sorted_.shape[0] - 1)] <= p
        lo, hi = jnp.where(up & (mid < hi), mid + 1, lo), jnp.where(up, hi, mid)
    return lo


def _pairs(enters):
    """The (ray, box) pairs of a bool (N, K) as a function of their rank: `enters` packed
    into bit words, and `pair(p)` giving the ray and box of the p-th pair in ray-major
    order (valid for p below the returned total), with no prefix sum over the N · K
    entries (XLA:CPU's cumsum of 40,000 entries cost more than the triangle tests)."""
    n, k = enters.shape
    words = -(-k // WORD)
    bits = jnp.pad(enters, ((0, 0), (0, words * WORD - k))).reshape(n * words, WORD)
    shift = jnp.arange(WORD, dtype=jnp.uint32)
    packed = jnp.sum(bits.astype(jnp.uint32) << shift, axis=1, dtype=jnp.uint32)
    count = jax.lax.population_count(packed).astype(jnp.int32)
    upto = jnp.cumsum(count)  # (N · words,) pairs up to and including each word

    def pair(p):
        w = jnp.minimum(_count_at_most(upto, p), n * words - 1)
        bit = _select_bit(packed[w], p - (upto[w] - count[w]))
        return w // words, (w % words) * WORD + bit

    return upto[-1], pair


def _cast_pairs(objects: Triangles, obj, origin, direction, length) -> Hit:
    """`cast` of N rays (obj, length (N,); origin, direction (N, 3)), each against its mesh
    `objects[obj]`, through the clusters: every ray is slab-tested against every box, and
    the (ray, box) pairs where it enters one, over all N rays, are taken in rounds of
    `PAIRS_PER_RAY` · N pairs; each pair tests its box's triangles and keeps the nearest
    hit per ray (then its lowest row). A box holds every hit of its triangles, so the rays
    get the brute force's nearest hit, face and tie-break included (its distance to a few
    ulps: see the module's docstring)."""
    n, k = origin.shape[0], objects.lo.shape[1]
    g = objects.v0.shape[1] // k
    room = max(MIN_PAIRS, int(PAIRS_PER_RAY * n))
    total, pair = _pairs(_boxes_entered(objects, obj, origin, direction, length))
    big = jnp.int32(np.iinfo(np.int32).max)
    slot = jnp.arange(room, dtype=jnp.int32)

    def one_round(carry):
        first, dist, row = carry
        p = first + slot
        real = p < total
        ray, box = pair(p)
        rows = box[:, None] * g + jnp.arange(g, dtype=jnp.int32)  # (P, g)
        mesh = obj[ray]
        # Each pair's box as one contiguous block of its mesh's rows (P, g, 3).
        blocks = lambda a: a.reshape(a.shape[0], k, g, 3)[mesh, box]  # noqa: E731
        pick = lambda a: tuple(blocks(a)[..., i] for i in range(3))  # noqa: E731
        v0, e1, e2 = pick(objects.v0), pick(objects.e1), pick(objects.e2)
        t = _hit_distances(v0, e1, e2, origin[ray], direction[ray], length[ray])  # (P, g)
        t = jnp.where(real[:, None], t, jnp.inf)
        pair_t, pair_row = _nearest(t, rows)
        ray = jnp.where(real, ray, n)  # row n: dropped
        new = dist.at[ray].min(pair_t, mode="drop")
        kept = jnp.where(dist == new, row, big)
        mine = jnp.where(pair_t == new[jnp.minimum(ray, n - 1)], pair_row, big)
        return first + room, new, kept.at[ray].min(mine, mode="drop")

    init = (jnp.int32(0), jnp.full((n,), jnp.inf, origin.dtype), jnp.full((n,), big))
    _, dist, row = jax.lax.while_loop(lambda c: c[0] < total, one_round, init)
    return _first_hit(objects, obj, dist, row, length)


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


def cast_clustered(objects: Triangles, obj, origin, direction, length) -> Hit:
    """`cast_in` through the clusters (see the module's docstring): the brute force's hits."""
    obj = jnp.broadcast_to(obj, origin.shape[:1])
    return _cast_flat(objects, obj, origin, direction, length)


@jax.custom_batching.custom_vmap
def _cast_flat(objects: Triangles, obj, origin, direction, length) -> Hit:
    """`_cast_pairs` of N rays, each with its mesh's index."""
    return _cast_pairs(objects, obj, origin, direction, length)


@_cast_flat.def_vmap
def _cast_batched(size, batched, objects, obj, origin, direction, length):
    """`_cast_flat` over a batch (of trials): the batch's rays as one set of rays, so
    one round of pairs serves every lane (a lane whose rays enter no box costs nothing
    beyond its slab tests). Each lane with its own stack of meshes (`objects` batched)
    becomes a stack of size · O meshes."""
    obj = obj if batched[1] else jnp.broadcast_to(obj, (size,) + obj.shape)
    if any(jax.tree.leaves(batched[0])):
        objects = jax.tree.map(
            lambda a, b: a if b else jnp.broadcast_to(a, (size,) + a.shape), objects, batched[0]
        )
        count = objects.v0.shape[1]
        obj = obj + count * jnp.arange(size, dtype=obj.dtype)[:, None]
        objects = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), objects)
    ray = [
        a if b else jnp.broadcast_to(a, (size,) + a.shape)
        for a, b in zip((origin, direction, length), batched[2:], strict=True)
    ]
    per = obj.shape[1]
    flat = lambda a: a.reshape((size * per,) + a.shape[2:])  # noqa: E731
    hit = _cast_flat(objects, flat(obj), *(flat(a) for a in ray))
    out = jax.tree.map(lambda a: a.reshape((size, per) + a.shape[1:]), hit)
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
