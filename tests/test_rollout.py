"""The batched JAX rollout equals the serial NumPy + MuJoCo C reference, trial by trial.

float64 on both sides (conftest pins x64), so whole trajectories agree to rounding: the
same contact after every probe, the same outcome, the same probe count and time.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hgjax.names import Outcome
from hgjax.reference import serial
from hgjax.trial import kinematics, pool, probe, rollout
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from hgjax.trial.sensing import seed_words
from scenes.scene import build_scene
from scenes.triangles import padded, stack

OBJECTS = ("sphere", "cube", "concave_cube", "capped_cylinder")
PARAMS = ControllerParams()
PROBES = rollout.max_probes(PARAMS)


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


def _inputs(quat, steps, switching, obj, seeds=None):
    n = len(quat)
    return rollout.TrialInputs(
        quat=jnp.asarray(quat),
        pos=jnp.zeros((n, 3)),
        step_size=jnp.asarray(steps, float),
        controller=jnp.asarray(switching, jnp.int32),  # 0 convex, 1 switching
        seed=jnp.asarray(seed_words(np.arange(n) if seeds is None else seeds)),
        obj=jnp.asarray(np.broadcast_to(obj, n), jnp.int32),
    )


def _present(result: rollout.Result) -> list[str]:
    """The fields a result has: `held` is None outside physics sensing."""
    return [name for name in rollout.Result._fields if getattr(result, name) is not None]


@pytest.fixture(scope="module")
def model():
    """All four study objects in one stack, as the runner gives them to the rollout."""
    pad = padded(max(len(build_scene(o).mesh.faces) for o in OBJECTS))
    objects = stack([build_scene(o).triangles(pad_to=pad, dtype=np.float64) for o in OBJECTS])
    return Model(hand=kinematics.make_hand(), objects=objects)


def _take(model, which):
    """The model with only the objects `which` (indices) in its stack."""
    return Model(model.hand, jax.tree.map(lambda a: a[which], model.objects), model.clustered)


TRACE = jax.jit(jax.vmap(lambda m, p, i: rollout.trace(m, p, i, PROBES), in_axes=(None, None, 0)))


@pytest.mark.parametrize("name", OBJECTS)
def test_whole_trials_match_the_serial_reference(model, name):
    """Each trial picks its object out of the stack of all four."""
    scene = build_scene(name)
    n = 4
    quat = _poses(OBJECTS.index(name), n)
    switching = np.array([False, True, False, True])
    steps = np.array([0.002, 0.002, 0.005, 0.005])
    res, rec = TRACE(model, PARAMS, _inputs(quat, steps, switching, OBJECTS.index(name)))
    hand_c = serial.SerialHand(scene)
    for i in range(n):
        law = "switching" if switching[i] else "convex"
        ref = serial.simulate(scene, quat[i], np.zeros(3), steps[i], law, i, PARAMS, hand_c)
        where = f"{name} trial {i} ({law}, {steps[i] * 1000:g} mm)"
        assert Outcome(int(res.outcome[i])) == ref.outcome, where
        assert int(res.n_probes[i]) == ref.n_probes, where
        np.testing.assert_allclose(
            float(res.time_s[i]), ref.time_s, rtol=1e-6, err_msg=where
        )  # ray distances agree to ~1e-8 m
        contacts = np.asarray(rec.x[i, : ref.n_probes + 1])
        np.testing.assert_allclose(contacts, np.array(ref.contacts), atol=1e-6, err_msg=where)


def test_a_batch_of_mixed_objects_gives_each_trial_its_result_alone(model):
    """Trials of two objects in one batch (and one compile for every value) end as they
    do in a batch of their own object alone."""
    fn = jax.jit(rollout.batch)
    pair = _take(model, np.array([0, 2]))  # sphere, concave cube
    quat, steps = _poses(1, 4), [0.004, 0.002, 0.004, 0.002]
    switching, which = [False, True, True, False], np.array([0, 1, 1, 0])
    mixed = fn(pair, PARAMS, _inputs(quat, steps, switching, which))
    jax.block_until_ready(fn(pair, PARAMS, _inputs(quat, steps, switching, 1 - which)))
    assert fn._cache_size() == 1
    for k in (0, 1):
        rows = np.flatnonzero(which == k)
        alone = jax.jit(rollout.batch)(
            _take(pair, np.array([k])),
            PARAMS,
            _inputs(quat[rows], np.take(steps, rows), np.take(switching, rows), 0, rows),
        )
        for name in _present(alone):
            np.testing.assert_allclose(
                getattr(mixed, name)[rows],
                getattr(alone, name),
                rtol=1e-12,
                atol=1e-15,
                err_msg=f"object {k}: {name}",
            )


def test_lane_pool_gives_every_trial_the_result_of_one_batch(model):
    """7 trials of two objects on 2 lanes, looked at every 3 probes: refills, trials that
    end mid-segment and idle lanes at the end all happen; each trial ends as it does in
    one batch, and a pool told to run the first 4 runs no other."""
    n = 7
    inputs = _inputs(
        _poses(3, n),
        np.linspace(0.002, 0.008, n),
        np.arange(n) % 2 == 1,
        np.where(np.arange(n) < 5, OBJECTS.index("concave_cube"), OBJECTS.index("cube")),
    )
    params = PARAMS.replace(t_max=60.0)  # short trials, some of them timeouts
    one = jax.jit(rollout.batch)(model, params, inputs)
    pooled_fn = jax.jit(lambda m, p, i, c: pool.pool(m, p, i, lanes=2, segment=3, count=c))
    assert len(set(np.asarray(one.n_probes))) > 2, "trials should end at different probes"
    # All 7, then the first 4 alone (the rest padding a chunk, never run: zero rows).
    for count in (n, 4):
        pooled = jax.tree.map(np.asarray, pooled_fn(model, params, inputs, count))
        for name in _present(pooled):
            np.testing.assert_array_equal(getattr(pooled, name)[count:], 0, err_msg=name)
        for name in ("outcome", "n_probes", "recoveries"):
            np.testing.assert_array_equal(
                getattr(pooled, name)[:count], getattr(one, name)[:count], err_msg=name
            )
        # float64 on both sides; XLA may round the same arithmetic differently in the
        # last bit in two programs (vectorised or not), so values agree to rounding.
        for name in ("time_s", "force_residual", "moment_residual", "x", "n"):
            np.testing.assert_allclose(
                getattr(pooled, name)[:count],
                getattr(one, name)[:count],
                rtol=1e-12,
                atol=1e-15,
                err_msg=name,
            )


@pytest.mark.parametrize(
    "ended, spread, outcome",
    [
        (Outcome.RUNNING, 0.0, Outcome.RUNNING),
        (Outcome.DONE, 0.0, Outcome.DONE),
        (Outcome.TIMEOUT_CYCLING, 0.0, Outcome.TIMEOUT_EQUILIBRIUM),
        # One of 16 contacts 2 mm off: 1.875 mm from the mean, within one 2 mm step.
        (Outcome.TIMEOUT_CYCLING, 0.002, Outcome.TIMEOUT_EQUILIBRIUM),
        (Outcome.TIMEOUT_CYCLING, 0.0022, Outcome.TIMEOUT_CYCLING),  # 2.06 mm from the mean
        (Outcome.TIMEOUT_CYCLING, 0.01, Outcome.TIMEOUT_CYCLING),
        (Outcome.LOST_CONTACT, 0.0, Outcome.LOST_CONTACT),
        (Outcome.UNREACHABLE, 0.0, Outcome.UNREACHABLE),
        (Outcome.NONFINITE, 0.0, Outcome.NONFINITE),
    ],
)
def test_a_timeout_is_told_settled_or_cycling_at_the_end(ended, spread, outcome):
    """A trial that ran out of time ends an equilibrium if its contacts settled, else
    cycling; every other end is kept, and a trial still running (a `trace` cut short) has
    no outcome rather than "done"."""
    x = jnp.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    history = jnp.broadcast_to(x, (rollout.HISTORY, 2, 3)).at[0, :, 0].add(spread)
    s = rollout.Trial(
        at=rollout.Contact(q=jnp.zeros(4), x=x, n=jnp.sign(x)),
        fingers=None,
        law=(),
        x_prev=x,
        n_prev=x,
        t=jnp.asarray(1.0),
        probes=jnp.asarray(3),
        recoveries=jnp.asarray(0),
        outcome=jnp.asarray(int(ended)),
        key=None,
        history=history,
        stage=None,
        clear=None,
    )
    inputs = rollout.TrialInputs(
        quat=None, pos=None, step_size=jnp.asarray(0.002), controller=None, seed=None, obj=None
    )
    res = rollout.result(inputs, s)
    assert Outcome(int(res.outcome)) == outcome
    assert float(res.spread_steps) == pytest.approx(spread * 15 / 16 / 0.002)


def test_lane_pool_casts_and_reaches_at_two_sites_whatever_a_lanes_stage(model, monkeypatch):
    """The pool's program holds one touch for every stage (`probe.touch`: the open hand's
    check, the first touch and the probes): two casts (a touch's rays, then its links)
    and two IKs (the first touch's approach, then the reach), counted as the program is
    traced; the refills start trials without a cast or an IK of their own."""
    calls = {"cast": 0, "ik": 0}

    def counted(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)

        return wrapper

    monkeypatch.setattr(probe, "_cast", counted("cast", probe._cast))
    monkeypatch.setattr(kinematics, "ik", counted("ik", kinematics.ik))
    inputs = _inputs(_poses(3, 4), np.full(4, 0.004), np.arange(4) % 2 == 1, 0)
    jax.jit(lambda m, p, i: pool.pool(m, p, i, lanes=2, segment=3)).trace(model, PARAMS, inputs)
    assert calls == {"cast": 2, "ik": 2}


def test_a_replay_ends_as_its_batch_did():
    """`rollout.traced` replays one trial as lane 0 of `rollout.WIDTH` copies: a program
    of one trial alone (a batch axis of one, which XLA drops) rounds otherwise, and on an
    AVX2 CPU the study's concave-cube trial 8799 then ended TIMEOUT_CYCLING where its
    batch ended TIMEOUT_EQUILIBRIUM. Each replay here ends as its trial in one batch of
    both, to the bit."""
    from hgjax.bench import EXPERIMENT, PAPER, concave_cube_trials
    from hgjax.host import columns, program
    from hgjax.host.sweep import load_sweep

    rows = concave_cube_trials(2)  # trials 6000 and 8799, the experiment's first and last
    keys = columns.object_keys(rows)
    model = program.make_model(jax.devices("cpu")[:1], [build_scene(*k) for k in keys])
    params = next(e for e in load_sweep(PAPER).experiments if e.id == EXPERIMENT).params()
    whole = jax.jit(rollout.batch)(model, params, columns.trial_inputs(rows, len(rows), keys))
    for i, tid in enumerate(rows["trial_id"]):
        one = columns.one_trial(rows.loc[rows["trial_id"] == tid], keys)
        res, _ = rollout.traced(model, params, one, probes=rollout.max_probes(params))
        assert int(res.outcome) == int(whole.outcome[i]), tid
        np.testing.assert_array_equal(np.asarray(res.x), np.asarray(whole.x[i]))
