"""Ray casting: `geometry.cast` against independent references, in float32 and float64.

The references are a plain NumPy Möller–Trumbore loop written here, trimesh's own ray
intersector, trimesh's face normals, and `mjx.ray`. Every ray set is exactly representable
in float32, so the float32 and float64 casts see the same rays and share one reference.
"""

import contextlib
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import trimesh
from mujoco import mjx

from hgjax.trial import geometry
from hgjax.trial.model import Model
from scenes import scene
from scenes.objects import OBJECT_NAMES
from scenes.triangles import padded, stack, triangles_from_mesh

DTYPES = ("float32", "float64")
DIST_TOL = {"float32": 5e-6, "float64": 1e-10}
"""Distance tolerance (m): float32 rounds the ray-to-vertex offsets (~0.1 m) at ~1e-8."""
NORMAL_TOL = {"float32": 1e-6, "float64": 1e-12}
TRIMESH_TOL = 1e-7
"""trimesh's ray intersector is only good to ~1e-8 m (relative ~1e-7) even in float64."""
RAY_LENGTH = 0.3
"""Longer than any chord of any object seen from `_OUTSIDE_RADIUS`."""
_OUTSIDE_RADIUS = 0.1
"""Ray origins outside the object sit on this sphere (m); every object fits in 0.05 m."""
_INSIDE_RADIUS = 0.005
"""Ray origins within this ball (m) around the centre are inside every object."""
BATCHES = (1, 31, 32, 300)
"""R = 32 and up once hit an XLA:CPU fusion bug in `cast`; 1 and 31 sit below it."""
N_RAYS = 300

CAST = jax.jit(geometry.cast)
"""`geometry.cast` compiled once per shape (through the clusters, its default)."""
CAST_BRUTE = jax.jit(geometry.cast_brute)
cast_world_jit = jax.jit(geometry.cast_world)


# --------------------------------------------------------------------------- helpers


@pytest.fixture(params=DTYPES)
def dtype(request):
    """Each dtype name; x64 is on for float64 (conftest pins it; this holds without it).

    The float32 tests cast every input, so they run in float32 either way.
    """
    with jax.enable_x64(True) if request.param == "float64" else contextlib.nullcontext():
        yield request.param


def _mesh(name: str) -> trimesh.Trimesh:
    return scene.build_scene(name).mesh


def _pad() -> int:
    """The padded triangle count that holds every built-in object, as the runner pads."""
    return padded(max(len(_mesh(name).faces) for name in OBJECT_NAMES))


def _f32(a) -> np.ndarray:
    """float64 values that float32 holds exactly."""
    return np.asarray(a, np.float32).astype(np.float64)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@functools.cache
def _rays(name: str, seed: int = 0, n: int = N_RAYS):
    """Shuffled rays at the object: aimed from outside, random from outside, from inside.

    Returns:
        origin (n, 3) m, direction (n, 3) unit, outside (n,) bool: whether the origin is
        outside the object. All float64 values that float32 holds exactly.
    """
    mesh = _mesh(name)
    rng = np.random.default_rng(seed)
    n_aimed, n_random = n // 2, n // 4
    n_inside = n - n_aimed - n_random
    on_sphere = _OUTSIDE_RADIUS * _unit(rng.normal(size=(n_aimed + n_random, 3)))
    aim = rng.uniform(-0.8, 0.8, (n_aimed, 3)) * mesh.extents / 2
    direction = np.concatenate(
        [
            _unit(aim - on_sphere[:n_aimed]),
            _unit(rng.normal(size=(n_random, 3))),
            _unit(rng.normal(size=(n_inside, 3))),
        ]
    )
    inside = (
        _INSIDE_RADIUS * rng.uniform(0, 1, (n_inside, 1)) * _unit(rng.normal(size=(n_inside, 3)))
    )
    origin = np.concatenate([on_sphere, inside])
    outside = np.arange(n) < n_aimed + n_random
    order = rng.permutation(n)
    return _f32(origin[order]), _f32(direction[order]), outside[order]


def reference_t(corners: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Distance of every ray to every triangle (R, T), inf where missed: plain Möller–Trumbore.

    Both faces count; hits at t <= 0 (behind the origin) do not.

    Args:
        corners: (T, 3, 3) triangle vertices. origin, direction: (R, 3).
    """
    v0, e1, e2 = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    out = np.full((len(origin), len(corners)), np.inf)
    for r in range(len(origin)):
        p = np.cross(direction[r], e2)
        det = np.einsum("ij,ij->i", e1, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = origin[r] - v0
            u = np.einsum("ij,ij->i", s, p) * inv
            q = np.cross(s, e1)
            v = (q @ direction[r]) * inv
            t = np.einsum("ij,ij->i", q, e2) * inv
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        out[r, hit] = t[hit]
    return out


@functools.cache
def _reference(name: str, seed: int = 0):
    """`reference_t` of `_rays(name, seed)` against the object's float64 mesh."""
    origin, direction, _ = _rays(name, seed)
    return reference_t(_mesh(name).triangles, origin, direction)


def _check_hits(got: geometry.Hit, ref_t: np.ndarray, length, dtype: str, normals=None):
    """Compare `got` with the first hits within `length` that `ref_t` (R, T) implies.

    Where several faces tie for the first hit (an edge), any of them is right, so the
    face is checked by its own reference distance, not by index.

    Args:
        normals: (T, 3) outward face normals of the reference mesh; None skips normals.
    """
    got = jax.tree.map(np.asarray, got)
    length = np.broadcast_to(np.asarray(length, np.float64), ref_t.shape[:1])
    t = np.where(ref_t <= length[:, None], ref_t, np.inf)
    dist = t.min(axis=1)
    hit = np.isfinite(dist)
    rows = np.flatnonzero(hit)
    assert got.dist.dtype == np.dtype(dtype) and got.face.dtype == np.int32
    np.testing.assert_array_equal(got.hit, hit, err_msg="hit")
    np.testing.assert_allclose(
        got.dist[hit], dist[hit], rtol=0, atol=DIST_TOL[dtype], err_msg="dist"
    )
    np.testing.assert_array_equal(got.dist[~hit], length[~hit].astype(dtype), err_msg="dist (miss)")
    np.testing.assert_array_equal(got.face[~hit], -1, err_msg="face (miss)")
    np.testing.assert_allclose(
        ref_t[rows, got.face[rows]], dist[rows], rtol=0, atol=DIST_TOL[dtype], err_msg="face"
    )
    np.testing.assert_array_equal(got.normal[~hit], 0.0, err_msg="normal (miss)")
    if normals is not None:
        np.testing.assert_allclose(
            got.normal[rows],
            normals[got.face[rows]],
            rtol=0,
            atol=NORMAL_TOL[dtype],
            err_msg="normal",
        )


def _jnp(a, dtype):
    return jnp.asarray(a, dtype)


# --------------------------------------------------------------------------- cast


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_cast_matches_numpy_reference_and_trimesh(name, dtype):
    mesh = _mesh(name)
    origin, direction, outside = _rays(name)
    tris = scene.build_scene(name).triangles(dtype=dtype)
    got = CAST(
        tris, _jnp(origin, dtype), _jnp(direction, dtype), jnp.full(len(origin), RAY_LENGTH, dtype)
    )
    ref_t = _reference(name)
    # trimesh's face normals are an independent account of "outward".
    _check_hits(got, ref_t, RAY_LENGTH, dtype, normals=mesh.face_normals)
    hit, normal = np.asarray(got.hit), np.asarray(got.normal)
    assert hit[~outside].all(), "a ray from inside missed the wall"
    assert 0.3 < hit[outside].mean() < 1, "the ray set should both hit and miss"
    # The first hit on a closed, outward-wound surface enters it from outside, leaves from inside.
    facing = np.einsum("ij,ij->i", normal, direction)
    assert (facing[hit & outside] < 0).all() and (facing[~outside] > 0).all()

    loc, ray, _ = mesh.ray.intersects_location(
        origin[outside], direction[outside], multiple_hits=False
    )
    trimesh_hit = np.zeros(outside.sum(), bool)
    trimesh_hit[ray] = True
    np.testing.assert_array_equal(hit[outside], trimesh_hit, err_msg="hit vs trimesh")
    trimesh_dist = np.einsum("ij,ij->i", loc - origin[outside][ray], direction[outside][ray])
    np.testing.assert_allclose(
        np.asarray(got.dist)[outside][ray],
        trimesh_dist,
        rtol=0,
        atol=DIST_TOL[dtype] + TRIMESH_TOL,
        err_msg="dist vs trimesh",
    )


@pytest.mark.parametrize("batch", BATCHES)
def test_batch_sizes_jit_and_eager_agree(batch, dtype):
    """Every object padded to one size: one compile per batch size and dtype.

    The op-by-op (eager) call, which XLA cannot fuse, is compared in float32 only, the
    rollout's dtype: each new shape costs it ~2 s of per-op compiles on this CPU.
    """
    pad = max(len(_mesh(name).faces) for name in OBJECT_NAMES)
    for name in OBJECT_NAMES:
        origin, direction, _ = _rays(name)
        args = (
            scene.build_scene(name).triangles(pad_to=pad, dtype=dtype),
            _jnp(origin[:batch], dtype),
            _jnp(direction[:batch], dtype),
            jnp.full(batch, RAY_LENGTH, dtype),
        )
        jitted = CAST(*args)
        _check_hits(jitted, _reference(name)[:batch], RAY_LENGTH, dtype, _mesh(name).face_normals)
        if dtype != "float32":
            continue
        eager = geometry.cast(*args)
        np.testing.assert_array_equal(jitted.hit, eager.hit, err_msg=f"{name}: jit vs eager hit")
        np.testing.assert_array_equal(jitted.face, eager.face, err_msg=f"{name}: jit vs eager face")
        for field in ("dist", "normal"):
            np.testing.assert_allclose(
                getattr(jitted, field),
                getattr(eager, field),
                rtol=0,
                atol=DIST_TOL[dtype],
                err_msg=f"{name}: jit vs eager {field}",
            )


@pytest.mark.parametrize("name", ["cube", "concave_cube"])
def test_cast_world_equals_casting_the_moved_mesh(name, dtype):
    rng = np.random.default_rng(1)
    quat = _f32(rng.normal(size=4))
    pos = _f32(rng.uniform(-0.02, 0.02, 3))
    rot_ref = np.zeros(9)
    mujoco.mju_quat2Mat(rot_ref, quat / np.linalg.norm(quat))
    rot_ref = rot_ref.reshape(3, 3)
    rot = geometry.quat_to_mat(_jnp(quat, dtype))
    np.testing.assert_allclose(rot, rot_ref, atol=NORMAL_TOL[dtype], err_msg="quat_to_mat")

    mesh = _mesh(name)
    moved = mesh.copy()
    moved.apply_transform(np.block([[rot_ref, pos[:, None]], [np.zeros((1, 3)), 1.0]]))
    origin, direction, _ = _rays(name)
    origin = _f32(origin + pos)
    length = np.full(len(origin), RAY_LENGTH)
    got = cast_world_jit(
        scene.build_scene(name).triangles(dtype=dtype),
        rot,
        _jnp(pos, dtype),
        _jnp(origin, dtype),
        _jnp(direction, dtype),
        _jnp(length, dtype),
    )
    ref_t = reference_t(moved.triangles, origin, direction)
    _check_hits(got, ref_t, RAY_LENGTH, dtype, normals=moved.face_normals)
    world = triangles_from_mesh(moved.vertices, moved.faces, dtype=dtype)
    direct = CAST(world, _jnp(origin, dtype), _jnp(direction, dtype), _jnp(length, dtype))
    np.testing.assert_array_equal(got.hit, direct.hit, err_msg="hit vs moved mesh")
    np.testing.assert_allclose(got.dist, direct.dist, rtol=0, atol=DIST_TOL[dtype])


def test_padded_triangles_are_never_hit(dtype):
    """Padding sits at the object's origin as zero-area triangles; rays through it miss it."""
    name = "concave_cube"
    mesh = _mesh(name)
    n = len(mesh.faces)
    tris = scene.build_scene(name).triangles(pad_to=n + 77, dtype=dtype)
    assert np.all(np.asarray(tris.normal[n:]) == 0) and np.all(np.asarray(tris.e1[n:]) == 0)
    rng = np.random.default_rng(2)
    # Rays from inside straight through the origin, where every padded triangle lies.
    start = _f32(_INSIDE_RADIUS * _unit(rng.normal(size=(40, 3))))
    origin = np.concatenate([_rays(name)[0], start])
    direction = np.concatenate([_rays(name)[1], _f32(_unit(-start))])
    got = CAST(
        tris, _jnp(origin, dtype), _jnp(direction, dtype), jnp.full(len(origin), RAY_LENGTH, dtype)
    )
    assert np.asarray(got.face).max() < n
    ref_t = np.concatenate(
        [_reference(name), reference_t(mesh.triangles, origin[-40:], direction[-40:])]
    )
    _check_hits(got, ref_t, RAY_LENGTH, dtype, mesh.face_normals)

    # Nothing but padding, posed anywhere: rays aimed at the padded point never hit.
    only_pad = triangles_from_mesh(np.zeros((3, 3)), np.zeros((0, 3), int), pad_to=8, dtype=dtype)
    rot, pos = jnp.eye(3, dtype=dtype), _jnp(_f32([0.01, -0.02, 0.03]), dtype)
    ray_origin = _jnp(_f32(np.asarray(pos) - 0.05 * direction[-40:]), dtype)
    miss = cast_world_jit(
        only_pad, rot, pos, ray_origin, _jnp(direction[-40:], dtype), jnp.ones(40, dtype)
    )
    assert not np.asarray(miss.hit).any()
    with pytest.raises(ValueError, match="pad_to"):
        scene.build_scene(name).triangles(pad_to=n - 1)


@pytest.mark.parametrize("name", ["cube", "concave_cube"])
def test_length_bounds_the_hits(name, dtype):
    origin, direction, _ = _rays(name)
    ref_t = _reference(name)
    first = ref_t.min(axis=1)
    hits = np.isfinite(first)
    # Stop just short of the first hit, then just past it; plus zero-length rays.
    length = _f32(np.where(hits, first, 0.05) * np.where(np.arange(len(first)) % 2, 0.999, 1.001))
    length[::7] = 0.0
    tris = scene.build_scene(name).triangles(dtype=dtype)
    got = CAST(tris, _jnp(origin, dtype), _jnp(direction, dtype), _jnp(length, dtype))
    _check_hits(got, ref_t, length, dtype, _mesh(name).face_normals)
    assert np.all(np.asarray(got.dist) <= length.astype(dtype))
    short = (np.arange(len(first)) % 2 == 1) | (length == 0)
    assert not np.asarray(got.hit)[short].any()
    assert np.asarray(got.hit)[hits & ~short].all()


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_rays_from_inside_hit_the_wall(name, dtype):
    """Origins anywhere at least 1 mm inside the solid (by signed distance, not by rays)."""
    mesh = _mesh(name)
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.5, 0.5, (400, 3)) * mesh.extents
    origin = _f32(points[trimesh.proximity.signed_distance(mesh, points) > 1e-3][:64])
    direction = _f32(_unit(rng.normal(size=origin.shape)))
    assert len(origin) >= 32
    tris = scene.build_scene(name).triangles(dtype=dtype)
    got = CAST(tris, _jnp(origin, dtype), _jnp(direction, dtype), jnp.ones(len(origin), dtype))
    assert np.asarray(got.hit).all()
    assert np.all(np.asarray(got.dist) > 1e-3 - DIST_TOL[dtype])
    _check_hits(got, reference_t(mesh.triangles, origin, direction), 1.0, dtype, mesh.face_normals)
    assert (np.einsum("ij,ij->i", np.asarray(got.normal), direction) > 0).all()


# --------------------------------------------------------------------------- mjx.ray


def test_mjx_ray_and_cast_agree():
    """Float32: the concave cube's mesh geom on its mocap body, at a random pose, seen by both.

    (tests/test_scene.py compares `mjx.ray` with MuJoCo C on every object.)
    """
    with jax.enable_x64(False):  # a float32 model, whatever conftest pins
        _mjx_ray_and_cast_agree("concave_cube")


def _mjx_ray_and_cast_agree(name):
    sc = scene.build_scene(name)
    model = mjx.put_model(sc.model)
    group = tuple(int(g == scene.OBJECT_GROUP) for g in range(mujoco.mjNGROUP))
    rng = np.random.default_rng(4)
    quat = _f32(_unit(rng.normal(size=4)))
    pos = _f32(rng.uniform(-0.01, 0.01, 3))
    origin, direction, _ = _rays(name)
    origin = origin + pos

    @jax.jit
    def both(pos, quat, origin, direction):
        d = mjx.make_data(model).replace(mocap_pos=pos[None], mocap_quat=quat[None])
        d = mjx.kinematics(model, d)
        dist, _ = jax.vmap(lambda p, v: mjx.ray(model, d, p, v, geomgroup=group))(origin, direction)
        rot = geometry.quat_to_mat(quat)
        hit = geometry.cast_world(
            sc.triangles(), rot, pos, origin, direction, jnp.full(len(origin), 1.0)
        )
        return dist, hit

    dist, hit = both(*(jnp.asarray(a, jnp.float32) for a in (pos, quat, origin, direction)))
    dist, hit = np.asarray(dist), jax.tree.map(np.asarray, hit)
    np.testing.assert_array_equal(dist >= 0, hit.hit, err_msg="hit")
    np.testing.assert_allclose(dist[hit.hit], hit.dist[hit.hit], rtol=0, atol=1e-5, err_msg="dist")


def test_one_pass_and_two_pass_nearest_agree_on_ties():
    """The GPU's variadic reduce and the CPU's min-then-index pick the same hit: the
    nearest, and the lowest row index among equally near ones, whatever order the rows
    come in (the clustered cast tests rows out of order)."""
    rng = np.random.default_rng(0)
    hits = rng.uniform(size=(64, 500)) < 0.05
    t = np.where(hits, rng.integers(1, 5, (64, 500)).astype(np.float32), np.inf)
    t[0] = np.inf  # a ray that hits nothing
    index = np.stack([rng.permutation(500) for _ in range(64)]).astype(np.int32)
    one = jax.jit(geometry._nearest_one_pass)(jnp.asarray(t), jnp.asarray(index))
    two = jax.jit(geometry._nearest_two_pass)(jnp.asarray(t), jnp.asarray(index))
    dist = np.min(t, axis=1)
    lowest = np.min(np.where(t == dist[:, None], index, 10**6), axis=1)
    finite = np.isfinite(dist)
    for got in (one, two):
        np.testing.assert_array_equal(got[0], dist)
        np.testing.assert_array_equal(np.asarray(got[1])[finite], lowest[finite])


# --------------------------------------------------------------------------- clusters


def _probe_like_rays(name: str, n: int, seed: int):
    """Rays like a rollout's: short ones from just off the surface along ±normal and
    sideways, and long ones (links) past and through the object."""
    mesh = _mesh(name)
    rng = np.random.default_rng(seed)
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normal = mesh.face_normals[faces]
    kind = rng.integers(0, 3, n)
    origin = points + 0.002 * normal
    direction = np.where(
        (kind == 0)[:, None],
        -normal,
        _unit(rng.normal(size=(n, 3)) - (kind == 1)[:, None] * normal),
    )
    length = np.where(kind == 2, rng.uniform(0.025, 0.07, n), rng.uniform(0.0, 0.015, n))
    return _f32(origin), _f32(_unit(direction)), _f32(length)


def _assert_same_hits(got, want, what):
    for field in geometry.Hit._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(got, field)), np.asarray(getattr(want, field)), f"{what}: {field}"
        )


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_clusters_hold_every_face_once_in_boxes_that_contain_them(name):
    mesh = _mesh(name)
    tris = triangles_from_mesh(mesh.vertices, mesh.faces, pad_to=_pad())
    face = np.asarray(tris.face)
    assert len(face) % geometry.CLUSTER == 0 and len(face) >= _pad()
    # Zero-area slivers of a boolean (no ray hits them) are left out; every other face is in.
    assert sorted(face[face >= 0]) == np.flatnonzero(mesh.area_faces > 0).tolist()
    corners = mesh.vertices[mesh.faces]  # float64 corners in the mesh's order
    lo, hi = np.asarray(tris.lo), np.asarray(tris.hi)
    for j, rows in enumerate(face.reshape(-1, geometry.CLUSTER)):
        rows = rows[rows >= 0]
        if len(rows) == 0:
            assert np.all(lo[j] > hi[j]), "an empty cluster has an empty box"
            continue
        inside = corners[rows].reshape(-1, 3)
        assert np.all(inside >= lo[j] + geometry.BOX_MARGIN / 2), j
        assert np.all(inside <= hi[j] - geometry.BOX_MARGIN / 2), j
    # Rows hold their face's own triangle (float32 rounding aside).
    v0 = np.asarray(tris.v0)[face >= 0]
    np.testing.assert_allclose(v0, corners[face[face >= 0], 0], atol=1e-7)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_cast_equals_brute_force_exactly(name, dtype):
    """One call and a vmapped batch (whose few open rays go to the brute force), on
    rollout-like rays and the aimed, random and inside rays of `_rays`: every field of
    every hit, bit for bit (the same arithmetic on the same triangles)."""
    mesh = _mesh(name)
    tris = triangles_from_mesh(mesh.vertices, mesh.faces, pad_to=_pad(), dtype=dtype)
    o, d, n = _probe_like_rays(name, 600, seed=1)
    o2, d2, _ = _rays(name)
    origin, direction = np.concatenate([o, o2]), np.concatenate([d, d2])
    length = np.concatenate([n, np.full(len(o2), 0.08)])
    args = [_jnp(a, dtype) for a in (origin, direction, length)]
    want = CAST_BRUTE(tris, *args)
    _assert_same_hits(CAST(tris, *args), want, "one call")
    lanes = jax.jit(jax.vmap(geometry.cast, in_axes=(None, 0, 0, 0)))
    batched = lanes(tris, *(a.reshape((75, 12) + a.shape[1:]) for a in args))
    _assert_same_hits(
        jax.tree.map(lambda a: a.reshape((900,) + a.shape[2:]), batched), want, "batch"
    )


@pytest.mark.parametrize("open_rays", ["a few", "many"])
def test_open_rays_go_to_the_brute_force(monkeypatch, open_rays):
    """With one cluster per ray, most rays through an object are left open: a few go to
    the brute force in one round, many in several; both equal it. The lanes hold
    different objects (a batch of mixed meshes)."""
    monkeypatch.setattr(geometry, "_cast_clusters", functools.partial(_CAST_CLUSTERS, nearest=1))
    names = ["sphere", "concave_cube", "capped_cylinder", "cube"]
    meshes = stack(
        [triangles_from_mesh(_mesh(m).vertices, _mesh(m).faces, pad_to=_pad()) for m in names]
    )
    lanes, per = 32, 6
    which = np.arange(lanes) % len(names)
    rays = [_probe_like_rays(names[w], per, seed=i) for i, w in enumerate(which)]
    origin, direction, length = (np.stack([r[k] for r in rays]) for k in range(3))
    # Rays across a whole object enter many boxes; all of them ("many"), or three
    # among rays that start far off and point away ("a few").
    across = np.zeros((lanes, per), bool)
    across.flat[[5, 70, 150] if open_rays == "a few" else slice(None)] = True
    start = np.array([0.1, 0.0013, 0.0021]) + np.arange(per)[:, None] * [0, 0.001, 0.0007]
    origin = np.where(across[..., None], start, 0.5)
    direction = np.where(across[..., None], [-1.0, 0.0, 0.0], _unit(np.ones(3)))
    length = np.where(across, 0.2, length)
    args = [jnp.asarray(a, jnp.float32) for a in (origin, direction, length)]
    mesh = jax.tree.map(lambda a: a[which], meshes)
    stacked = (None, 0, 0, 0, 0)  # the stack whole, each lane its object's index
    _, exact = jax.vmap(geometry._cast_clusters, in_axes=stacked)(meshes, which, *args)
    n_open = int(np.sum(~np.asarray(exact)))
    room = max(8, lanes * per // geometry.FALLBACK_SHARE)
    assert (0 < n_open <= room) if open_rays == "a few" else (n_open > room), n_open
    want = jax.jit(jax.vmap(geometry.cast_brute))(mesh, *args)
    got = jax.jit(jax.vmap(geometry.cast_in, in_axes=stacked))(meshes, which, *args)
    _assert_same_hits(got, want, f"{open_rays}, indexed")
    got = jax.jit(jax.vmap(geometry.cast))(mesh, *args)  # each lane its own mesh
    _assert_same_hits(got, want, open_rays)


_CAST_CLUSTERS = geometry._cast_clusters


def test_the_cast_is_chosen_at_trace_time_by_the_caller():
    """`clustered` is static: the clustered cast's program holds `cast_clustered` (a
    custom batching rule), the brute force's does not, and both hit alike."""
    tris = scene.build_scene("cube").triangles(pad_to=512)
    rays = (jnp.array([[0.1, 0.001, 0.002]]), jnp.array([[-1.0, 0.0, 0.0]]), jnp.array([0.2]))
    programs = {
        c: str(jax.make_jaxpr(lambda *a, c=c: geometry.cast(*a, clustered=c))(tris, *rays))
        for c in (True, False)
    }
    assert "custom_vmap_call" in programs[True]
    assert "custom_vmap_call" not in programs[False]
    hits = [CAST(tris, *rays), jax.jit(geometry.cast, static_argnums=4)(tris, *rays, False)]
    _assert_same_hits(*hits, "clustered against brute force")
    assert bool(hits[0].hit[0])


def test_the_models_cast_is_part_of_its_compiled_program():
    """A jitted function of the model compiles once per `Model.clustered`, which the jit
    cache sees (it is part of the model's tree, not a global read while tracing)."""
    objects = stack([scene.build_scene("cube").triangles(pad_to=512)])
    rays = (jnp.array([[0.1, 0.001, 0.002]]), jnp.array([[-1.0, 0.0, 0.0]]), jnp.array([0.2]))
    fn = jax.jit(lambda m, *r: geometry.cast_in(m.objects, 0, *r, clustered=m.clustered))
    hits = [fn(Model(None, objects, c), *rays) for c in (True, False, True)]
    assert fn._cache_size() == 2
    for hit in hits[1:]:
        _assert_same_hits(hit, hits[0], "each cast")


def test_a_subdivided_mesh_gives_the_same_hits(dtype):
    """The concave cube with every triangle split in four (bench --scaling's finer meshes)
    is the same surface: rays hit it at the same distances with the same normals."""
    mesh = _mesh("concave_cube")
    fine = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    assert len(fine[1]) == 4 * len(mesh.faces)
    o, d, n = _probe_like_rays("concave_cube", 300, seed=2)
    o2, d2, _ = _rays("concave_cube")
    origin, direction = np.concatenate([o, o2]), np.concatenate([d, d2])
    length = np.concatenate([n, np.full(len(o2), 0.08)])
    args = [_jnp(a, dtype) for a in (origin, direction, length)]
    hits = [
        CAST(triangles_from_mesh(v, f, dtype=dtype), *args)
        for v, f in ((mesh.vertices, mesh.faces), fine)
    ]
    (coarse, finer) = [jax.tree.map(np.asarray, h) for h in hits]
    np.testing.assert_array_equal(finer.hit, coarse.hit)
    np.testing.assert_allclose(finer.dist, coarse.dist, atol=DIST_TOL[dtype])
    np.testing.assert_allclose(finer.normal, coarse.normal, atol=NORMAL_TOL[dtype])
