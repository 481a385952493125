"""Physics sensing: the load cell's contact, MJX against MuJoCo C, and the trial's twin.

Each test has its own reference: a brute-force NumPy search for the contact on the
sphere; the analytic surface of a box and of a sphere, and MuJoCo C's contact list, for
the sensed contact; `mujoco.mj_step` for MJX's dynamics; the geometric trial for the
physics trial's outcome. float64 throughout (conftest).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hgjax.names import Outcome
from hgjax.trial import kinematics, physics, rollout
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from hgjax.trial.probe import Pose
from hgjax.trial.sensing import seed_words
from scenes import physics as scene
from scenes.scene import build_scene, open_pose
from scenes.triangles import stack, triangles_from_mesh

TOL_Q = 1e-10
"""rad. MJX and MuJoCo C step the same float64 model: measured apart by at most 1e-16 rad
over the 80 steps of the press (2e-14 N on the load cells), so any real difference in
collision, constraint or sensor code shows far above rounding."""
TOL_F = 1e-9
"""N (and N m) on the load cells' readings, for the same reason."""
PARAMS = ControllerParams(speed=0.05)
"""Five times the study's fingertip speed: a fifth of the steps, the same contacts."""


# ------------------------------------------------------------------ contact_from_wrench


def _fibonacci(count):
    i = np.arange(count) + 0.5
    z = 1 - 2 * i / count
    phi = np.pi * (1 + 5**0.5) * i
    return np.c_[np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z]


def _brute_force(force, torque, radius):
    """The object's normal n at the contact by search over the sphere: a contact at
    c − r n with force F leaves m + r n × F, which a soft finger can only make along n;
    the candidate (n·F > 0) whose leftover is most nearly along n, on a grid of 20,000
    directions, then twice on a finer patch around the best."""

    def residual(n):
        left = torque + radius * np.cross(n, force)
        return np.linalg.norm(np.cross(left, n), axis=-1) - 1e9 * (n @ force < 0)

    n = _fibonacci(20_000)
    best = n[np.argmin(np.where(n @ force > 0, residual(n), np.inf))]
    for half in (0.03, 0.0006):
        e1 = np.cross(best, [1.0, 0, 0] if abs(best[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(best, e1)
        a, b = np.meshgrid(*(np.linspace(-half, half, 201),) * 2)
        cand = best + a.reshape(-1, 1) * e1 + b.reshape(-1, 1) * e2
        cand /= np.linalg.norm(cand, axis=1, keepdims=True)
        best = cand[np.argmin(np.where(cand @ force > 0, residual(cand), np.inf))]
    return best


unit = st.tuples(*(st.floats(-1, 1),) * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=25, deadline=None)
@given(
    n=unit,
    tangent=unit,
    tilt=st.floats(0.0, 0.7),
    magnitude=st.floats(0.1, 5.0),
    torsion=st.floats(-0.3, 0.3),
    radius=st.floats(0.003, 0.02),
    centre=st.tuples(*(st.floats(-0.1, 0.1),) * 3),
)
def test_contact_from_wrench_matches_brute_force(
    n, tangent, tilt, magnitude, torsion, radius, centre
):
    """A soft-finger contact anywhere on the sphere, its force up to 40° off the normal
    and a torsion up to 0.3 r|F|: the closed form finds the brute-force search's normal
    (to its grid, 3e-5 rad) and the true one, point and torsion."""
    n = np.asarray(n) / np.linalg.norm(n)
    t = np.cross(n, tangent)
    if np.linalg.norm(t) < 1e-3:
        t = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    force = magnitude * (np.cos(tilt) * n + np.sin(tilt) * t)
    tau = torsion * radius * magnitude
    centre = np.asarray(centre)
    point = centre - radius * n
    torque = np.cross(point - centre, force) + tau * n
    x, n_hat, tau_hat = (
        np.asarray(v) for v in physics.contact_from_wrench(force, torque, centre, radius)
    )
    np.testing.assert_allclose(n_hat, _brute_force(force, torque, radius), atol=2e-4)
    np.testing.assert_allclose(n_hat, n, atol=1e-9)
    np.testing.assert_allclose(x, point, atol=1e-11)
    np.testing.assert_allclose(tau_hat, tau, atol=1e-12)


# ------------------------------------------------------------------ the sensed contact


def _physics_model(mesh):
    """The physics-sensing Model of a convex mesh (one piece) and its MuJoCo model; the
    mesh's triangles serve the links' test."""
    mj = scene.physics_model([mesh.vertices])
    objects = stack([triangles_from_mesh(mesh.vertices, mesh.faces, dtype=np.float64)])
    model = Model(
        hand=kinematics.make_hand(),
        objects=objects,
        sensing="physics",
        physics=physics.make_physics(mj),
    )
    return model, mj


SPHERE_R = 0.03
BOX = 0.05


def _objects():
    """The box and a sphere fine enough (icosphere of 5,120 faces: 1.2° between
    neighbouring facets) that its hull's normals are the analytic sphere's to ~1°."""
    return {
        "cube": (trimesh.creation.box(extents=(BOX,) * 3), _true_box),
        "sphere": (trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R), _true_sphere),
    }


def _true_box(p):
    """The box's outward normal at the face nearest to p (object frame) and p's
    distance from that face."""
    axis = np.argmax(np.abs(p))
    n = np.zeros(3)
    n[axis] = np.sign(p[axis])
    return n, abs(abs(p[axis]) - BOX / 2)


def _true_sphere(p):
    return p / np.linalg.norm(p), abs(np.linalg.norm(p) - SPHERE_R)


@pytest.mark.parametrize("name", ["cube", "sphere"])
def test_sensed_contact_is_the_true_one(name):
    """The first touch of a tilted box and sphere: the load cells' contact lies within
    0.5 mm of the analytic surface and its normal within 2° of the analytic one. The
    soft contact lets the pressed tip sink into the surface (0.1–0.35 mm seen), and the
    point read is the tip's deepest: MuJoCo C's contact at the same joint angles says
    how deep, and the two agree to 0.1 mm (and 2° in the normal)."""
    mesh, truth = _objects()[name]
    model, mj = _physics_model(mesh)
    rot = Rotation.from_rotvec([0.05, 0.35, 0.1])
    pose = Pose(
        rot=jnp.asarray(rot.as_matrix()), pos=jnp.array([0.0, 0.002, 0.0]), obj=jnp.int32(0)
    )
    touch, clear = jax.jit(physics.first_touch)(model, PARAMS, pose)
    assert bool(clear) and np.all(touch.ok)
    x, n = np.array(touch.at.x), np.array(touch.at.n)
    offs = []
    for i in range(2):
        p = rot.inv().apply(x[i] - np.asarray(pose.pos))
        n_true, off = truth(p)
        offs.append(off)
        assert off < 5e-4, f"finger {i}: {off * 1e3:.3f} mm off the surface"
        angle = np.degrees(np.arccos(np.clip(n_true @ rot.inv().apply(n[i]), -1, 1)))
        assert angle < 2.0, f"finger {i}: normal {angle:.2f}° off"
    # MuJoCo C at the same joint angles: its contact list as the second reference.
    d = mujoco.MjData(mj)
    d.qpos[:8] = np.asarray(touch.at.q)
    d.qpos[8:11] = np.asarray(pose.pos)
    d.qpos[11:] = rot.as_quat()[[3, 0, 1, 2]]
    mujoco.mj_forward(mj, d)
    tips = [mj.geom(g).id for g in scene.TIP_BODIES]
    for i in range(2):
        con = [c for c in d.contact[: d.ncon] if tips[i] in (c.geom1, c.geom2)]
        assert len(con) >= 1, f"finger {i}: no contact in MuJoCo C"
        c = con[0]
        normal = c.frame[:3] * (1 if c.geom1 == tips[i] else -1)  # from the tip to the object
        assert np.degrees(np.arccos(np.clip(-normal @ n[i], -1, 1))) < 2.0
        # MuJoCo puts the contact halfway into the overlap; the load cell's point is about
        # the sphere's deepest, the whole overlap below the surface. About: the force acts
        # at MuJoCo's point, so a force tilted by friction meets the sphere up to
        # |dist| / 2 · tan(tilt) from it.
        deepest = c.pos - 0.5 * c.dist * normal
        assert np.linalg.norm(deepest - x[i]) < 1e-4, f"finger {i}: {deepest} vs {x[i]}"
        assert abs(offs[i] + c.dist) < 1e-4, f"finger {i}: {offs[i]:.2e} m under, C {c.dist:.2e}"


# ------------------------------------------------------------------ MJX against MuJoCo C


def test_mjx_steps_as_mujoco_c():
    """A short press on the box, the same setpoints in MJX and in `mujoco.mj_step` (the
    object held in place in both): 40 steps closing the fingertips from 3 mm off the
    sides to 1 mm inside, then 40 holding. Per step, the hand's joint angles agree to
    TOL_Q and the load cells to TOL_F."""
    mesh = trimesh.creation.box(extents=(BOX,) * 3)
    model, mj = _physics_model(mesh)
    phys = model.physics
    side = np.array([1.0, -1.0])[:, None]
    tips = lambda gap: np.c_[side * (BOX / 2 + scene.TIP_RADIUS + gap), np.zeros(2), np.zeros(2)]  # noqa: E731
    q_off = scene.centre_ik(open_pose(), tips(0.003))
    q_in = scene.centre_ik(q_off, tips(-0.001))
    ramp = np.clip(np.arange(1, 81) / 40, 0, 1)[:, None]
    ctrl = q_off + ramp * (q_in - q_off)  # (80, nq)
    pose = Pose(rot=jnp.eye(3), pos=jnp.zeros(3), obj=jnp.int32(0))
    d0 = physics.rest(phys, pose, jnp.asarray(q_off))

    def run(d, c):
        d = physics.step(phys, d.replace(ctrl=c), d0)
        return d, (d.qpos[:8], d.sensordata)

    _, (q_mjx, s_mjx) = jax.jit(lambda d, c: jax.lax.scan(run, d, c))(d0, jnp.asarray(ctrl))
    d = mujoco.MjData(mj)
    d.qpos[:8] = q_off
    q_c, s_c = [], []
    for c in ctrl:
        d.ctrl[:] = c
        d.qpos[8:], d.qvel[8:] = mj.qpos0[8:], 0.0
        mujoco.mj_step(mj, d)
        q_c.append(d.qpos[:8].copy())
        s_c.append(d.sensordata.copy())
    q_c, s_c = np.array(q_c), np.array(s_c)
    assert np.linalg.norm(s_c[-1, :3]) > 0.5, "the reference never pressed"
    np.testing.assert_allclose(np.asarray(q_mjx), q_c, atol=TOL_Q)
    np.testing.assert_allclose(np.asarray(s_mjx), s_c, atol=TOL_F)


# ------------------------------------------------------------------ the geometric twin


@pytest.mark.slow
def test_physics_trial_matches_its_geometric_twin():
    """Two trials on the sphere, tilted 11° (convex-only) and 2° (switching) about the
    rotation axis, step 2 mm, in each sensing: the same outcome, done (the geometric
    twins take 2 probes each), and in physics a grasp that holds.

    Not the cube: on its parallel faces the law's composition is discontinuous at
    f_n = 0 (N(δ_f) is the identity only at exactly zero), and the load cell's normals,
    0.1–0.3° apart, give a tiny f_n whose direction takes most of the moment step away;
    the geometric twin's exact face normals do not (seen at 23° and 34°: done in 5 and 8
    probes geometric, timeout and lost contact in physics)."""
    sc = build_scene("sphere")
    model, _ = _physics_model(sc.mesh)
    geometric = Model(hand=model.hand, objects=model.objects)
    quat = Rotation.from_rotvec([[0.0, 0.2, 0.05], [0.03, 0.0, 0.02]]).as_quat()[:, [3, 0, 1, 2]]
    inputs = rollout.TrialInputs(
        quat=jnp.asarray(quat),
        pos=jnp.zeros((2, 3)),
        step_size=jnp.full(2, 0.002),
        controller=jnp.array([0, 1], jnp.int32),
        seed=jnp.asarray(seed_words(np.arange(2))),
        obj=jnp.zeros(2, jnp.int32),
    )
    params = PARAMS.replace(t_max=100.0)
    geo = jax.jit(rollout.batch)(geometric, params, inputs)
    phy = jax.jit(rollout.batch)(model, params, inputs)
    assert geo.held is None
    assert np.all(np.asarray(geo.outcome) == Outcome.DONE)
    np.testing.assert_array_equal(np.asarray(phy.outcome), np.asarray(geo.outcome))
    assert np.all(np.asarray(phy.held))


# ------------------------------------------------------------------ the hold test


def _box_model(friction):
    """The box's physics Model with every contact's sliding friction `friction` (and
    torsional friction scaled with it from MuJoCo's default 0.005 m)."""
    mj = scene.physics_model([trimesh.creation.box(extents=(BOX,) * 3).vertices])
    mj.geom_friction[:, 0] = friction
    mj.geom_friction[:, 1] = 0.005 * friction
    model, _ = _physics_model(trimesh.creation.box(extents=(BOX,) * 3))
    return Model(
        hand=model.hand, objects=model.objects, sensing="physics", physics=physics.make_physics(mj)
    )


def test_a_box_pinched_across_parallel_faces_holds_and_a_slippery_one_does_not():
    """The first touch of a box tilted 4° about y, as quick-physics's cube trials are:
    the fingertips close on a line 4.5 mm off the box's centre. With friction μ = 1 the
    squeeze (two fingers of ~0.92 N) can bear 1.8 N along the faces and the soft
    fingers' torsion the push's moment about the contacts' line, so the 0.5 N pushes
    must not move it (held); at μ = 0.05 friction bears 0.09 N, under the 0.5 N pushes
    along the faces, so the box must slide out (not held); and so at μ = 1 must it when
    the hold test squeezes with 0.05 N (`hold_squeeze`): friction bears 0.1 N. Coulomb's
    bound decides each case by a factor of 3.6 or more, far from the tolerance's
    compliance. Squeezed with 15 N at μ = 1 it must hold too: the fingers' forces differ
    (14.3 and 12.1 N) and the released box moves 4.7 mm until they balance, unpushed,
    past the tolerance; the pushes are measured from that rest, not from the pose."""
    rot = Rotation.from_rotvec([0.0, np.radians(4.0), 0.0])
    pose = Pose(rot=jnp.asarray(rot.as_matrix()), pos=jnp.zeros(3), obj=jnp.int32(0))
    first, hold = jax.jit(physics.first_touch), jax.jit(physics.hold)
    held = {}
    for friction in (1.0, 0.05):
        model = _box_model(friction)
        touch, clear = first(model, PARAMS, pose)
        assert bool(clear) and np.all(touch.ok)
        assert np.all(np.abs(np.asarray(touch.at.x)[:, 2]) > 0.003)  # off the centre
        held[friction] = bool(hold(model, PARAMS, pose, touch.at))
        if friction == 1.0:
            weak = bool(hold(model, PARAMS.replace(hold_squeeze=0.05), pose, touch.at))
            strong = bool(hold(model, PARAMS.replace(hold_squeeze=15.0), pose, touch.at))
    assert (held, weak, strong) == ({1.0: True, 0.05: False}, False, True)


def test_a_trials_hold_is_measured_from_the_unpushed_release():
    """The rollout's hold, through its stages (`rollout._batch_physics`, not
    `physics.hold`): a trial on the box above, tilted 4° about y, is done at its first
    touch (the parallel faces' normals balance at once), and it holds squeezed with 1 N
    and with 15 N. At 15 N the fingers' unequal forces move the released box 4.7 mm
    unpushed (`bench/hold_release.py`); measured from the pose instead of from that
    release, the trial read "not held"."""
    model = _box_model(1.0)
    quat = Rotation.from_rotvec([[0.0, np.radians(4.0), 0.0]]).as_quat()[:, [3, 0, 1, 2]]
    inputs = rollout.TrialInputs(
        quat=jnp.asarray(quat),
        pos=jnp.zeros((1, 3)),
        step_size=jnp.full(1, 0.002),
        controller=jnp.zeros(1, jnp.int32),
        seed=jnp.asarray(seed_words(np.arange(1))),
        obj=jnp.zeros(1, jnp.int32),
    )
    batch = jax.jit(rollout.batch)
    for squeeze in (1.0, 15.0):
        res = batch(model, PARAMS.replace(t_max=20.0, hold_squeeze=squeeze), inputs)
        assert int(res.outcome[0]) == Outcome.DONE and int(res.n_probes[0]) == 0
        assert bool(res.held[0]), f"squeezed with {squeeze} N: not held"


# ------------------------------------------------------------------ sensor noise


@pytest.mark.parametrize("force_noise, torque_noise", [(0.02, 0.0), (0.0, 1e-4), (0.02, 1e-4)])
def test_sensor_noise_tilts_the_sensed_normal_by_its_stated_size(force_noise, torque_noise):
    """A 1 N push along the object's normal through the fingertip's centre, read through
    load cells with Gaussian noise of std σ_F on each force component and σ_τ on each
    torque component: to first order the sensed normal tilts about each tangential axis
    by σ_F / |F| (the force's direction) and σ_τ / (r |F|) (the moment moves the line of
    action across the sphere), independently, so by √(σ_F²/|F|² + σ_τ²/(r|F|)²) rad per
    axis; the normal's own component is unbiased to second order. Measured over 4,000
    draws: the per-axis spread within 5% of that (sampling error 1.6%, the first
    order's neglect ~1e-3), and no mean tilt beyond 4 standard errors."""
    mj = scene.physics_model([trimesh.creation.box(extents=(BOX,) * 3).vertices])
    phys = physics.make_physics(mj)
    params = PARAMS.replace(force_noise=force_noise, torque_noise=torque_noise)
    n = np.array([0.6, 0.0, 0.8])
    f = 1.0
    sensordata = np.zeros(mj.nsensordata)
    for adr in np.asarray(phys.force_adr):
        sensordata[adr : adr + 3] = -f * n  # the tip passes the link the object's push
    d = type(
        "Data",
        (),
        dict(
            site_xmat=jnp.broadcast_to(jnp.eye(3), (mj.nsite, 3, 3)),
            site_xpos=jnp.zeros((mj.nsite, 3)),
            sensordata=jnp.asarray(sensordata),
        ),
    )
    keys = jax.random.split(jax.random.key(7), 4000)
    _, sensed = jax.jit(jax.vmap(lambda key: physics._sensed(phys, params, d, key)))(keys)
    sensed = np.asarray(sensed)[:, 0]  # (draws, 3), the first finger's
    t1 = np.array([0.0, 1.0, 0.0])
    t2 = np.cross(n, t1)
    expected = np.hypot(force_noise / f, torque_noise / (scene.TIP_RADIUS * f))
    for t in (t1, t2):
        tilt = sensed @ t
        assert abs(np.std(tilt) / expected - 1) < 0.05, (np.std(tilt), expected)
        assert abs(np.mean(tilt)) < 4 * expected / np.sqrt(len(tilt))
    np.testing.assert_allclose(np.linalg.norm(sensed, axis=1), 1.0, atol=1e-12)
