"""The batched JAX rollout equals the serial NumPy + MuJoCo C reference, trial by trial.

float64 on both sides (conftest pins x64), so whole trajectories agree to rounding: the
same contact after every probe, the same outcome, the same probe count and time.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hgjax import kinematics, rollout, serial
from hgjax.params import ControllerParams
from hgjax.scene import build_scene

OBJECTS = ("sphere", "cube", "concave_cube", "capped_cylinder")
PAD = 4608
PROBES = 801  # rollout.max_probes of the default parameters
PARAMS = ControllerParams()


def _poses(seed, n):
    """Study-like orientations about y, tilted slightly off the symmetry plane.

    Exactly in the plane y = 0 many rays graze mesh edges, where MuJoCo C and the JAX
    caster may pick different (equally right) faces; a tilt keeps the comparison sharp.
    """
    rng = np.random.default_rng(seed)
    about_y = Rotation.from_rotvec(
        np.c_[np.zeros(n), np.deg2rad(rng.uniform(0, 90, n)), np.zeros(n)]
    )
    tilt = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.03)
    return (about_y * tilt).as_quat()[:, [3, 0, 1, 2]]


@pytest.fixture(scope="module")
def traced():
    hand = kinematics.make_hand()
    fn = jax.jit(
        jax.vmap(
            lambda h, t, i, p: rollout.trace(h, t, i, p, PROBES), in_axes=(None, None, 0, None)
        )
    )
    return hand, fn


@pytest.mark.parametrize("name", OBJECTS)
def test_whole_trials_match_the_serial_reference(traced, name):
    hand, fn = traced
    scene = build_scene(name)
    tris = scene.triangles(pad_to=PAD, dtype=np.float64)
    n = 4
    quat = _poses(OBJECTS.index(name), n)
    switching = np.array([False, True, False, True])
    steps = np.array([0.002, 0.002, 0.005, 0.005])
    inputs = rollout.TrialInputs(
        quat=jnp.asarray(quat),
        pos=jnp.zeros((n, 3)),
        step_size=jnp.asarray(steps),
        switching=jnp.asarray(switching),
        seed=jnp.asarray(rollout.seed_words(np.arange(n))),
    )
    res, rec = fn(hand, tris, inputs, PARAMS)
    hand_c = serial.SerialHand(scene)
    for i in range(n):
        ref = serial.simulate(
            scene, quat[i], np.zeros(3), steps[i], switching[i], i, PARAMS, hand_c
        )
        law = "switching" if switching[i] else "convex"
        where = f"{name} trial {i} ({law}, {steps[i] * 1000:g} mm)"
        assert rollout.OUTCOMES[int(res.outcome[i])] == ref.outcome, where
        assert int(res.n_probes[i]) == ref.n_probes, where
        np.testing.assert_allclose(
            float(res.time_s[i]), ref.time_s, rtol=1e-6, err_msg=where
        )  # ray distances agree to ~1e-8 m
        contacts = np.asarray(rec.x[i, : ref.n_probes + 1])
        np.testing.assert_allclose(contacts, np.array(ref.contacts), atol=1e-6, err_msg=where)


def test_rollout_compiles_once_across_objects_and_values():
    hand = kinematics.make_hand()
    fn = jax.jit(rollout.batch)
    for name, step in (("sphere", 0.004), ("concave_cube", 0.002)):
        tris = build_scene(name).triangles(pad_to=PAD, dtype=np.float64)
        inputs = rollout.TrialInputs(
            quat=jnp.asarray(_poses(1, 2)),
            pos=jnp.zeros((2, 3)),
            step_size=jnp.full(2, step),
            switching=jnp.array([False, True]),
            seed=jnp.asarray(rollout.seed_words([5, 6])),
        )
        jax.block_until_ready(fn(hand, tris, inputs, PARAMS.replace(tau_f=0.2)))
    assert fn._cache_size() == 1


def test_lane_pool_gives_every_trial_the_result_of_one_batch():
    """7 trials on 2 lanes, looked at every 3 probes: refills, trials that end mid-segment
    and idle lanes at the end all happen; each trial ends as it does in one batch."""
    hand = kinematics.make_hand()
    tris = build_scene("concave_cube").triangles(pad_to=PAD, dtype=np.float64)
    n = 7
    inputs = rollout.TrialInputs(
        quat=jnp.asarray(_poses(3, n)),
        pos=jnp.zeros((n, 3)),
        step_size=jnp.asarray(np.linspace(0.002, 0.008, n)),
        switching=jnp.asarray(np.arange(n) % 2 == 1),
        seed=jnp.asarray(rollout.seed_words(np.arange(n))),
    )
    params = PARAMS.replace(t_max=60.0)  # short trials, some of them timeouts
    one = jax.jit(rollout.batch)(hand, tris, inputs, params)
    pooled = jax.jit(lambda *a: rollout.pool(*a, lanes=2, segment=3))(hand, tris, inputs, params)
    assert len(set(np.asarray(one.n_probes))) > 2, "trials should end at different probes"
    for name in ("outcome", "n_probes", "recoveries"):
        np.testing.assert_array_equal(getattr(pooled, name), getattr(one, name), err_msg=name)
    # float64 on both sides; XLA may round the same arithmetic differently in the last
    # bit in two programs (vectorised or not), so values agree to rounding.
    for name in ("time_s", "force_residual", "moment_residual", "x", "n"):
        np.testing.assert_allclose(getattr(pooled, name), getattr(one, name), rtol=1e-12,
                                   atol=1e-15, err_msg=name)
