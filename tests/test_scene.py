"""Scenes: every model compiles, MJX kinematics and `mjx.ray` equal MuJoCo C, the study reaches.

MJX runs in float32 here, the rollout's dtype, against MuJoCo C in float64.
"""

import itertools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import trimesh
from conftest import assert_tree_close
from mujoco import mjx

from hgjax.trial import geometry, kinematics, probe
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from scenes import scene
from scenes.triangles import stack

SCENES = (
    ("sphere", 1.0),
    ("cube", 1.0),
    ("concave_cube", 1.0),
    ("capped_cylinder", 1.0),
    ("concave_cube", 1.5),
    ("concave_cube", 0.5),
)
"""Every object and size of the study (SPEC §5)."""
SCENE_IDS = [f"{name}-x{scale:g}" for name, scale in SCENES]
ORIENTATIONS_DEG = np.arange(0.0, 91.0, 15.0)
PERTURBATIONS_DEG = (-5.0, 0.0, 5.0)
POS_TOL = 1e-5
"""float32 MJX against float64 MuJoCo C: positions (m) and Jacobians (m/rad)."""
RAY_TOL = 1e-4
"""float32 `mjx.ray` against float64 `mj_ray` (m)."""
OBJECT_ONLY = tuple(int(g == scene.OBJECT_GROUP) for g in range(mujoco.mjNGROUP))
"""Geom group mask that lets a ray see the object and none of the hand."""


def _cap_depth(rim: float, depth: float, rho: float) -> float:
    """Depth at distance rho from its axis of a spherical cap of rim radius `rim` and
    depth `depth` (its sphere's radius is (rim² + depth²) / (2 depth))."""
    big_r = (rim**2 + depth**2) / (2 * depth)
    return np.sqrt(big_r**2 - rho**2) - (big_r - depth)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(scope="module", autouse=True)
def float32():
    """JAX in float32 for this module, whatever conftest pins: `mjx.put_model` then
    builds float32 models, as in a rollout."""
    with jax.enable_x64(False):
        yield


@pytest.fixture(scope="module")
def hand(float32):
    return kinematics.make_hand()


@pytest.fixture(scope="module")
def hand_c():
    """The hand for MuJoCo C: its model and `HandInfo`."""
    model = scene.hand_model()
    return model, scene.hand_info(model)


def _random_q(info: scene.HandInfo, n: int, seed: int) -> np.ndarray:
    """Joint angles uniform within the limits (n, nq), float32-exact."""
    q = np.random.default_rng(seed).uniform(info.lower, info.upper, (n, len(info.lower)))
    return q.astype(np.float32).astype(np.float64)


def _c_kinematics(model, q):
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


# --------------------------------------------------------------------------- models


@pytest.mark.parametrize(("name", "scale"), SCENES, ids=SCENE_IDS)
def test_scene_compiles_in_mujoco_and_mjx(name, scale):
    sc = scene.build_scene(name, scale)
    model = sc.model
    geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object")
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    assert model.nq == model.nv == 8 and model.nmocap == 1
    assert model.body_mocapid[body] == 0 and model.geom_bodyid[geom] == body
    assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH
    assert model.geom_group[geom] == scene.OBJECT_GROUP
    assert (np.delete(model.geom_group, geom) != scene.OBJECT_GROUP).all()
    # MuJoCo keeps the true (concave) triangles, not a hull: same count, same volume.
    mesh_id = model.geom_dataid[geom]
    faces = model.mesh_face[model.mesh_faceadr[mesh_id] :][: model.mesh_facenum[mesh_id]]
    verts = model.mesh_vert[model.mesh_vertadr[mesh_id] :][: model.mesh_vertnum[mesh_id]]
    assert len(faces) == len(sc.mesh.faces)
    kept = trimesh.Trimesh(verts, faces, process=False)
    assert kept.volume == pytest.approx(sc.mesh.volume, rel=1e-6)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mx = mjx.put_model(model)
    assert mx.nq == 8 and mx.ngeom == model.ngeom
    mjx.make_data(mx)


def test_hand_alone_compiles(hand, hand_c):
    model, info = hand_c
    assert model.nq == model.nv == 8 and model.nmocap == 0
    assert (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE).all()
    assert (info.lower < info.upper).all() and len(info.lower) == 8
    assert (model.site_bodyid[info.tip_site] == info.distal_body).all()
    assert hand.qpos0.shape == (2, scene.DOFS_PER_FINGER)
    mujoco.mj_forward(model, mujoco.MjData(model))


def test_concave_cube_volume_is_well_below_its_hull():
    for scale in (1.0, 1.5, 0.5):
        mesh = scene.build_scene("concave_cube", scale).mesh
        assert mesh.volume < 0.6 * mesh.convex_hull.volume


# --------------------------------------------------------------------------- kinematics


def test_kinematics_and_jacobian_match_mujoco_c(hand, hand_c):
    """The hinge chains' forward kinematics, the link points and IK's hinge Jacobian at the
    fingertips against MuJoCo C (`mj_kinematics`, `mj_comPos`, `mj_jac`). The Jacobian of
    a tip is zero on the other finger's DoFs, so each finger's own 4 columns are all of it."""
    model, info = hand_c
    q = _random_q(info, 16, seed=0)
    n = scene.DOFS_PER_FINGER
    bodies = model.jnt_bodyid[info.joint]

    @jax.jit
    @jax.vmap
    def chain_side(q):
        frames = kinematics.forward(hand, q)
        return {
            "xanchor": frames.anchor,
            "xaxis": frames.axis,
            "xpos": frames.pos,
            "fingertips": kinematics.link_points(hand, q)[:, -1],
            "link_points": kinematics.link_points(hand, q),
            "jacp": jax.vmap(kinematics.hinge_jacobian)(frames.axis, frames.anchor, frames.tip),
        }

    got = chain_side(jnp.asarray(q, jnp.float32))
    want = {key: [] for key in got}
    for qi in q:
        d = _c_kinematics(model, qi)
        mujoco.mj_comPos(model, d)
        jacp = np.zeros((2, 3, model.nv))
        for i in range(2):
            mujoco.mj_jac(
                model, d, jacp[i], None, d.site_xpos[info.tip_site[i]], info.distal_body[i]
            )
            other = np.delete(jacp[i], np.s_[i * n : (i + 1) * n], axis=1)
            assert np.all(other == 0)
        tips = d.site_xpos[info.tip_site]
        want["xanchor"].append(d.xanchor[info.joint])
        want["xaxis"].append(d.xaxis[info.joint])
        want["xpos"].append(d.xpos[bodies])
        want["fingertips"].append(tips)
        want["link_points"].append(np.concatenate([d.xpos[info.link_body], tips[:, None]], axis=1))
        want["jacp"].append(np.stack([jacp[i][:, i * n : (i + 1) * n] for i in range(2)]))
    assert_tree_close(got, {k: np.stack(v) for k, v in want.items()}, "kinematics", atol=POS_TOL)


def test_kinematics_equals_mjx(hand, hand_c):
    """`forward` is `mjx.kinematics` of the hand written for its hinge chains: the same
    formulas in the same dtype, so the same floats up to float32 rounding (XLA fuses
    their multiply-adds differently)."""
    model, info = hand_c
    mx = mjx.put_model(model)
    q = jnp.asarray(_random_q(info, 32, seed=2), jnp.float32)

    @jax.jit
    @jax.vmap
    def mjx_side(q):
        d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=q))
        bodies = jnp.asarray(model.jnt_bodyid[info.joint])
        joints, tips = jnp.asarray(info.joint), jnp.asarray(info.tip_site)
        return kinematics.Frames(
            d.xanchor[joints], d.xaxis[joints], d.xpos[bodies], d.site_xpos[tips]
        )

    got = jax.jit(jax.vmap(lambda q: kinematics.forward(hand, q)))(q)
    for name, a, b in zip(kinematics.Frames._fields, got, mjx_side(q), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=5e-8, err_msg=name)


@pytest.mark.parametrize("n", [3, 4])
def test_spd_solve_equals_lapack(n):
    """The unrolled Cholesky of IK against LAPACK on damped J Jᵀ systems like IK's: equal
    in float64, and in float32 within Cholesky's forward error bound, n² κ(A) ε."""
    rng = np.random.default_rng(n)
    for _ in range(20):
        J = rng.normal(scale=rng.uniform(1e-3, 0.1), size=(n, 4))
        A = J @ J.T + kinematics.IK_DAMPING**2 * np.eye(n)
        b = rng.normal(size=n)
        x = np.linalg.solve(A, b)
        with jax.enable_x64(True):
            got = kinematics.spd_solve(jnp.asarray(A, jnp.float64), jnp.asarray(b, jnp.float64))
        np.testing.assert_allclose(got, x, rtol=1e-8, atol=1e-10 * np.abs(x).max())
        A32, b32 = jnp.asarray(A, jnp.float32), jnp.asarray(b, jnp.float32)
        err = np.linalg.norm(np.asarray(kinematics.spd_solve(A32, b32), float) - x)
        bound = n**2 * np.linalg.cond(A) * np.finfo(np.float32).eps * np.linalg.norm(x)
        assert err <= bound, (err, bound)


def test_ik_reaches_reachable_targets_within_limits(hand, hand_c):
    """Targets are MuJoCo C's fingertips at random joint angles (so reachable).

    IK is local (8 damped steps), so it starts where the rollout starts it, near the
    answer: the true angles moved by up to 0.1 rad. A third of the true poses have
    joints on their limits, so a step that overshoots must be clamped.
    """
    model, info = hand_c
    params = ControllerParams()
    rng = np.random.default_rng(1)
    q_true = _random_q(info, 24, seed=1)
    on_limit = (np.arange(24)[:, None] % 3 == 0) & (rng.uniform(size=q_true.shape) < 0.5)
    nearest = np.where(q_true - info.lower < info.upper - q_true, info.lower, info.upper)
    q_true = np.where(on_limit, nearest, q_true)
    q0 = np.clip(q_true + rng.uniform(-0.1, 0.1, q_true.shape), info.lower, info.upper)
    targets = np.stack([_c_kinematics(model, qi).site_xpos[info.tip_site] for qi in q_true])

    ik = jax.jit(jax.vmap(lambda q0, x: kinematics.ik(hand, q0, x)))
    reach = ik(jnp.asarray(q0, jnp.float32), jnp.asarray(targets, jnp.float32))
    q, err = np.asarray(reach.q, np.float64), np.asarray(reach.err)
    assert (err < params.ik_tol).all(), f"worst IK error {err.max():.2e} m"
    lower, upper = info.lower.astype(np.float32), info.upper.astype(np.float32)
    assert (q >= lower).all() and (q <= upper).all()
    assert ((q == lower) | (q == upper)).any(), "no row exercised the clamp"
    # The error IK reports is the truth, by MuJoCo C.
    reached = np.stack([_c_kinematics(model, qi).site_xpos[info.tip_site] for qi in q])
    np.testing.assert_allclose(np.linalg.norm(reached - targets, axis=-1), err, atol=POS_TOL)
    # So are the link points it returns for the link checks.
    links = np.stack([_c_kinematics(model, qi).xpos[info.link_body] for qi in q])
    np.testing.assert_allclose(reach.points[:, :, :-1], links, atol=POS_TOL)
    np.testing.assert_allclose(reach.points[:, :, -1], reached, atol=POS_TOL)


# --------------------------------------------------------------------------- mjx.ray


def _concavity_rays(name: str, scale: float):
    """Rays (object frame) from 0.1 m out straight into the concavities, and the depth
    beyond the convex hull each should reach (m). None for convex objects.

    Concave cube: along each face's inward normal, at offsets rho < rim from the
    cavity's centre (the cap's depth at rho; the hull is the cube). Capped cylinder:
    along −x into the dish (the cap's depth at rho, less its depth at the cylinder's
    radius, where the dish meets the side and the hull's end face lies). The dimensions
    are the builders' defaults (`objects.builder_parameters`), in mm.
    """
    from scenes.objects import builder_parameters

    dims = {k: v * 1e-3 * scale for k, v in builder_parameters(name).items()}
    # Offsets from the cavity's axis, as a share of its radius. Not 0: each dimple's axis
    # runs through a mesh vertex, and there MuJoCo C's mj_ray can miss every triangle
    # around it (it did on the y axis; mjx.ray and geometry.cast hit).
    fractions = (0.02, 0.3, 0.6)
    rows = []
    if name == "concave_cube":
        rim, depth = dims["rim_mm"], dims["depth_mm"]
        for axis in np.eye(3):
            side = _unit(np.roll(axis, 1) + 0.37 * np.roll(axis, 2))
            for sign, f in itertools.product((1.0, -1.0), fractions):
                cap = _cap_depth(rim, depth, f * rim)
                rows.append((sign * 0.1 * axis + f * rim * side, -sign * axis, cap))
    elif name == "capped_cylinder":
        rim, depth, radius = dims["rim_mm"], dims["depth_mm"], dims["radius_mm"]
        edge = _cap_depth(rim, depth, min(rim, radius))
        for phi, f in itertools.product(np.linspace(0.1, 2 * np.pi, 4, endpoint=False), fractions):
            side = np.array([0.0, np.cos(phi), np.sin(phi)])
            cap = _cap_depth(rim, depth, f * rim) - edge
            rows.append((np.array([0.1, 0, 0]) + f * rim * side, np.array([-1.0, 0, 0]), cap))
    else:
        return None
    origin, direction, depth = (np.array(x) for x in zip(*rows, strict=True))
    return origin, direction, depth


def _random_rays(mesh, rng, n):
    """Rays from a 0.1 m sphere (object frame): 3/4 aimed into the box, 1/4 anywhere."""
    origin = 0.1 * _unit(rng.normal(size=(n, 3)))
    aim = rng.uniform(-0.9, 0.9, (n, 3)) * mesh.extents / 2
    direction = np.where(np.arange(n)[:, None] % 4 == 3, rng.normal(size=(n, 3)), aim - origin)
    return origin, _unit(direction)


_MJX_MISSES_THE_DISH = pytest.mark.xfail(
    tuple(int(v) for v in mujoco.__version__.split(".")[:2]) < (4, 1),
    strict=True,
    reason="before MuJoCo 4.1, mjx.ray gave distance 0 for every ray straight into the "
    "capped cylinder's dish since the dish spans the whole end (BUILDER_VERSION 5), where "
    "mj_ray and hgjax's caster find the dish; on 4.1.0 all three agree (the rollout does "
    "not use mjx.ray)",
)
_RAY_SCENES = [
    pytest.param(*s, id=i, marks=_MJX_MISSES_THE_DISH if s[0] == "capped_cylinder" else ())
    for s, i in zip(SCENES[:4], SCENE_IDS[:4], strict=True)
]


@pytest.mark.parametrize(("name", "scale"), _RAY_SCENES)
def test_mjx_ray_matches_mj_ray_and_keeps_concavities(name, scale):
    """Each object at scale 1 (the sizes only scale its vertices; each scene costs a compile)."""
    sc = scene.build_scene(name, scale)
    model = sc.model
    mx = mjx.put_model(model)

    @jax.jit
    def mjx_ray(pos, quat, origin, direction):
        d = mjx.make_data(mx).replace(mocap_pos=pos[None], mocap_quat=quat[None])
        d = mjx.kinematics(mx, d)
        return jax.vmap(lambda p, v: mjx.ray(mx, d, p, v, geomgroup=OBJECT_ONLY))(origin, direction)

    rng = np.random.default_rng(2)
    local_o, local_d = _random_rays(sc.mesh, rng, 96)
    special = _concavity_rays(name, scale)
    if special is not None:
        local_o, local_d = (
            np.concatenate([local_o, special[0]]),
            np.concatenate([local_d, special[1]]),
        )
    poses = [(np.zeros(3), np.array([1.0, 0, 0, 0]))]
    poses += [(rng.uniform(-0.01, 0.01, 3), _unit(rng.normal(size=4))) for _ in range(2)]
    data = mujoco.MjData(model)
    group = np.array(OBJECT_ONLY, np.uint8)
    geom_out = np.zeros(1, np.int32)
    object_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object")
    for pos, quat in poses:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        origin = (local_o @ rot.T + pos).astype(np.float32).astype(np.float64)
        direction = (local_d @ rot.T).astype(np.float32).astype(np.float64)
        data.mocap_pos[0], data.mocap_quat[0] = pos, quat
        mujoco.mj_kinematics(model, data)
        want = np.array(
            [
                mujoco.mj_ray(model, data, o, v, group, 1, -1, geom_out)
                for o, v in zip(origin, direction, strict=True)
            ]
        )
        dist, geom = (
            np.asarray(x)
            for x in mjx_ray(*(jnp.asarray(a, jnp.float32) for a in (pos, quat, origin, direction)))
        )
        where = f"{name} x{scale:g} at pos {pos}, quat {quat}"
        np.testing.assert_array_equal(dist >= 0, want >= 0, err_msg=f"{where}: hit")
        np.testing.assert_allclose(
            dist[want >= 0], want[want >= 0], rtol=0, atol=RAY_TOL, err_msg=f"{where}: dist"
        )
        np.testing.assert_array_equal(geom[want >= 0], object_geom)
        assert 0.2 < (want >= 0).mean() < 1, "the ray set should both hit and miss"
        if special is None:
            continue
        # Straight into a dimple or the dish: deeper than the convex hull by the cavity's depth.
        n = len(special[0])
        hull = sc.mesh.convex_hull
        loc, ray, _ = hull.ray.intersects_location(special[0], special[1], multiple_hits=False)
        assert sorted(ray) == list(range(n))
        hull_dist = np.linalg.norm(loc - special[0][ray], axis=1)[np.argsort(ray)]
        for label, d in (("mj_ray", want[-n:]), ("mjx.ray", dist[-n:])):
            np.testing.assert_allclose(
                d - hull_dist, special[2], rtol=0.02, atol=2e-4, err_msg=f"{where}: {label} depth"
            )


# --------------------------------------------------------------------------- reachability


@pytest.fixture(scope="module")
def first_touches(hand):
    """`probe.first_touch` for every scene × orientation × perturbation, in one compile.

    Returns:
        angles (A,) deg, touch (Touch with leaves (S, A, ...)), clear (S, A) bool.
    """
    scenes = [scene.build_scene(name, scale) for name, scale in SCENES]
    pad = max(len(sc.mesh.faces) for sc in scenes)
    model = Model(hand=hand, objects=stack([sc.triangles(pad_to=pad) for sc in scenes]))
    angles = (ORIENTATIONS_DEG[:, None] + np.array(PERTURBATIONS_DEG)[None]).ravel()
    params = ControllerParams()

    def one(obj, angle):
        half = jnp.deg2rad(angle) / 2
        quat = jnp.stack([jnp.cos(half), 0.0, jnp.sin(half), 0.0])  # about world y
        rot, pos = geometry.quat_to_mat(quat), jnp.zeros(3, jnp.float32)
        return probe.first_touch(model, params, probe.Pose(rot=rot, pos=pos, obj=obj))

    run = jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None)))
    touch, clear = run(jnp.arange(len(scenes)), jnp.asarray(angles, jnp.float32))
    return angles, jax.tree.map(np.asarray, touch), np.asarray(clear)


@pytest.mark.parametrize("index", range(len(SCENES)), ids=SCENE_IDS)
def test_every_study_pose_is_reachable_by_both_fingers(first_touches, index):
    angles, touch, clear = first_touches
    ok, clear = touch.ok[index], clear[index]
    assert clear.all(), f"open hand intersects the object at {angles[~clear]} deg"
    why = np.where(touch.reach_failed[index], "unreachable", "no touch")
    failed = [
        f"{angle:g} deg: {scene.FINGERS[k]} finger ({why[a, k]})"
        for a, angle in enumerate(angles)
        for k in range(ok.shape[1])
        if not ok[a, k]
    ]
    assert not failed, "first touch failed at " + "; ".join(failed)
