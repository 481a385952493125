"""The built-in controllers as `laws.Controller`s: JAX against their NumPy twins on random
inputs, the switching belief's thresholds, and one program running both controllers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_tree_close
from hypothesis import given, settings
from hypothesis import strategies as st

from hgjax.reference import law
from hgjax.trial import laws, rollout
from hgjax.trial.machine import Phase
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams

PARAMS = ControllerParams()
K = 2
STEP = 0.004
NAMES = ("convex", "switching")


def _sensed(x, n, x_prev, n_prev, touched, probes=3, params=PARAMS) -> laws.Sensed:
    return laws.Sensed(
        x=np.asarray(x, float),
        n=np.asarray(n, float),
        x_prev=np.asarray(x_prev, float),
        n_prev=np.asarray(n_prev, float),
        touched=np.asarray(touched, bool),
        phase=np.where(touched, Phase.CONVEX, Phase.RECOVER).astype(np.int32),
        probes=np.int32(probes),
        step_size=np.float64(STEP),
        settings=params,
    )


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@st.composite
def touches(draw):
    """Two fingers' latest touch and the one before: a small step on a surface of random
    curvature, so that σ falls on both sides of the thresholds and between them."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x_prev = rng.normal(size=(K, 3)) * 0.03
    n_prev = _unit(rng.normal(size=(K, 3)))
    x = x_prev + rng.normal(size=(K, 3)) * draw(st.sampled_from([1e-4, 1e-3, 4e-3]))
    n = _unit(n_prev + rng.normal(size=(K, 3)) * draw(st.sampled_from([0.0, 0.01, 0.1])))
    touched = np.array([draw(st.booleans()) for _ in range(K)])
    belief = np.array([draw(st.booleans()) for _ in range(K)])
    return _sensed(x, n, x_prev, n_prev, touched), belief


UPDATE = {
    name: jax.jit(lambda s, b, c=c: c.update(s, b, c.params))
    for name, c in zip(NAMES, laws.BUILTINS, strict=True)
}


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(case=touches())
def test_builtin_controllers_match_their_numpy_twins(name, case):
    """float64 on both sides: the same displacements, the same beliefs."""
    sensed, belief = case
    dx, new = UPDATE[name](sensed, belief)
    twin = law.TWINS[name]
    ref_dx, ref_new = twin.update(sensed, belief, twin.params)
    np.testing.assert_array_equal(new, ref_new, err_msg=f"{name}: belief")
    assert_tree_close(dx, ref_dx, f"{name}: dx", atol=1e-15)


def _signal_of(sigma):
    """A touch (x, n, x_prev, n_prev) per finger whose σ is `sigma` (K,), exactly: a step
    of 1 along x with the normal turned by −σ along x."""
    x_prev = np.zeros((K, 3))
    n_prev = np.tile([0.0, 0.0, 1.0], (K, 1))
    x = x_prev + [1.0, 0.0, 0.0]
    n = n_prev - np.asarray(sigma)[:, None] * [1.0, 0.0, 0.0]
    return x, n, x_prev, n_prev


def test_convex_only_never_believes_concave():
    sensed = _sensed(*_signal_of([1.0, 1.0]), touched=[True, True])  # far above a2
    _, belief = UPDATE["convex"](sensed, np.array([False, False]))
    np.testing.assert_array_equal(belief, False)


def test_switching_believes_concave_above_a2_and_convex_below_minus_a1_only():
    a1, a2 = PARAMS.a1, PARAMS.a2
    up = _sensed(*_signal_of([a2, np.nextafter(a2, 1)]), touched=[True, True])
    _, belief = UPDATE["switching"](up, np.array([False, False]))
    np.testing.assert_array_equal(belief, [False, True])
    down = _sensed(*_signal_of([-np.nextafter(a1, 1), -a1]), touched=[True, True])
    _, belief = UPDATE["switching"](down, np.array([True, True]))
    np.testing.assert_array_equal(belief, [False, True])


def test_a_finger_out_of_contact_learns_nothing():
    """A failed probe (or a retry) is no touch: its belief stays whatever σ says."""
    sensed = _sensed(*_signal_of([1.0, -1.0]), touched=[False, False])
    for start in ([False, True], [True, False]):
        _, belief = UPDATE["switching"](sensed, np.array(start))
        np.testing.assert_array_equal(belief, start)


def test_the_first_step_keeps_the_first_belief():
    """At the first step the previous touch is the first touch itself: σ = 0."""
    rng = np.random.default_rng(0)
    x, n = rng.normal(size=(K, 3)) * 0.03, _unit(rng.normal(size=(K, 3)))
    for name, c in zip(NAMES, laws.BUILTINS, strict=True):
        start = laws.finger_states(c, c.params, K)
        _, belief = UPDATE[name](_sensed(x, n, x, n, [True, True], probes=0), start)
        np.testing.assert_array_equal(belief, False, err_msg=name)


def test_one_program_runs_each_trial_on_its_own_controller():
    """`rollout.control` on a batch that mixes the controllers: each trial gets what its
    own controller gives alone, and only its own state changes; one compile serves both."""
    x, n, x_prev, n_prev = _signal_of([1.0, -1.0])
    model = Model(hand=None, objects=None)
    states = tuple(laws.finger_states(c, c.params, K) for c in laws.BUILTINS)
    trial = rollout.Trial(
        at=rollout.Contact(q=None, x=jnp.asarray(x), n=jnp.asarray(n)),
        fingers=rollout.Fingers(
            phase=jnp.zeros(K, jnp.int32), attempt=jnp.zeros(K, jnp.int32), pending=None
        ),
        law=states,
        x_prev=jnp.asarray(x_prev),
        n_prev=jnp.asarray(n_prev),
        t=None,
        probes=jnp.int32(3),
        recoveries=None,
        outcome=None,
        key=None,
        history=None,
        stage=None,
        clear=None,
    )
    which = np.array([0, 1, 1, 0], np.int32)
    batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (len(which), *a.shape)), trial)
    inputs = rollout.TrialInputs(
        quat=None, pos=None, step_size=jnp.full(len(which), STEP), controller=which, seed=None,
        obj=None,
    )  # fmt: skip
    control = jax.jit(jax.vmap(rollout.control, in_axes=(None, None, 0, 0)))
    dx, new, concave = control(model, PARAMS, inputs, batch)
    for i, c in enumerate(which):
        own = laws.BUILTINS[c]
        sensed = _sensed(x, n, x_prev, n_prev, [True, True], params=PARAMS)
        ref_dx, ref_state = own.update(sensed, states[c], own.params)
        assert_tree_close(dx[i], ref_dx, f"trial {i}: dx", atol=1e-15)
        np.testing.assert_array_equal(new[c][i], ref_state, err_msg=f"trial {i}: own state")
        np.testing.assert_array_equal(new[1 - c][i], states[1 - c], err_msg=f"trial {i}: other")
        np.testing.assert_array_equal(concave[i], ref_state, err_msg=f"trial {i}: concave")
    control(model, PARAMS, inputs._replace(controller=which[::-1].copy()), batch)
    assert control._cache_size() == 1
