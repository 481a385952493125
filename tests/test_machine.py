"""The per-finger state machine (SPEC §2): JAX against the NumPy `law.Finger`,
step for step, and the transitions one by one. The machine knows no law: the
controllers' beliefs are `test_laws`'s."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_tree_close
from hypothesis import given, settings
from hypothesis import strategies as st

from hgjax.reference import law
from hgjax.trial import machine
from hgjax.trial.machine import Event, Fingers, Phase
from hgjax.trial.params import RECOVERY_FACTORS, ControllerParams

PARAMS = ControllerParams()
K = 2

COMMAND = jax.jit(machine.command)
TRANSITION = jax.jit(machine.transition)
FINISH = jax.jit(machine.finish)


# --------------------------------------------------------------------------------------
# Helpers.


def _fingers(phase, attempt=0, pending=None) -> Fingers:
    """A state of K fingers from per-finger values (scalars broadcast)."""
    pending = np.zeros((K, 3)) if pending is None else np.asarray(pending, float)
    return Fingers(
        phase=jnp.asarray(np.broadcast_to(np.asarray(phase), (K,)), jnp.int32),
        attempt=jnp.asarray(np.broadcast_to(np.asarray(attempt), (K,)), jnp.int32),
        pending=jnp.asarray(np.broadcast_to(pending, (K, 3)), jnp.float64),
    )


def _event(touched, moved=None) -> Event:
    moved = np.zeros((K, 3)) if moved is None else np.asarray(moved, float)
    return Event(
        touched=jnp.asarray(np.broadcast_to(np.asarray(touched), (K,)), bool),
        moved=jnp.asarray(np.broadcast_to(moved, (K, 3))),
    )


def _reference_state(fingers: list[law.Finger]) -> Fingers:
    return Fingers(
        phase=np.array([int(f.phase) for f in fingers], np.int32),
        attempt=np.array([f.attempt for f in fingers], np.int32),
        pending=np.array([f.pending for f in fingers], float),
    )


def _reference_finish(fingers: list[law.Finger], done: bool, timed_out: bool) -> None:
    """SPEC §1 termination, read independently: a trial-level end moves every finger
    still searching (law phases and RECOVER) to DONE, else to TIMEOUT; ends stay."""
    for f in fingers:
        if f.phase in (Phase.CONVEX, Phase.CONCAVE, Phase.RECOVER):
            if done:
                f.phase = Phase.DONE
            elif timed_out:
                f.phase = Phase.TIMEOUT


def _assert_state(got: Fingers, expected: Fingers, name: str) -> None:
    assert got.phase.dtype == jnp.int32 and got.attempt.dtype == jnp.int32, name
    assert_tree_close(got, expected, name)  # exact: no arithmetic but ×0.5, ×0.25, ×0


# --------------------------------------------------------------------------------------
# Random event sequences.

# Zero or at least 1e-9 in size: ×0.25 of a tiny float would be a subnormal, which XLA
# on CPU flushes to zero.
COMPONENT = st.one_of(st.just(0.0), st.floats(1e-9, 0.01), st.floats(-0.01, -1e-9))


@st.composite
def episodes(draw):
    """1–30 steps of (dx_law, touched, end) for K fingers.

    Each episode has its own touch rate, so that long runs of failed probes (the whole
    recovery ladder into LOST) and long runs of touches both occur. `end` is the
    trial-level outcome after the step: rare, as in a rollout.
    """
    touch_rate = draw(st.sampled_from([2, 5, 8, 10]))  # out of 10
    steps = []
    for _ in range(draw(st.integers(1, 30))):
        dx_law = np.array([[draw(COMPONENT) for _ in range(3)] for _ in range(K)])
        touched = np.array([draw(st.integers(0, 9)) < touch_rate for _ in range(K)])
        end = draw(st.sampled_from(["none"] * 12 + ["done", "timeout", "both"]))
        steps.append((dx_law, touched, end))
    return steps


def _run_both(steps, params):
    """Step the JAX machine and reference fingers together, comparing after each call."""
    fingers = machine.init(K, jnp.float64)
    refs = [law.Finger() for _ in range(K)]
    _assert_state(fingers, _reference_state(refs), "init")
    for t, (dx_law, touched, end) in enumerate(steps):
        cmd = COMMAND(fingers, dx_law)
        ref_cmd = np.array([f.command(dx_law[i]) for i, f in enumerate(refs)])
        assert_tree_close(cmd, ref_cmd, f"step {t}: command")
        fingers = TRANSITION(fingers, Event(touched=touched, moved=cmd), params)
        for i, f in enumerate(refs):
            f.transition(bool(touched[i]), ref_cmd[i], params)
        _assert_state(fingers, _reference_state(refs), f"step {t}: transition")
        done, timed_out = end in ("done", "both"), end in ("timeout", "both")
        fingers = FINISH(fingers, jnp.asarray(done), jnp.asarray(timed_out))
        _reference_finish(refs, done, timed_out)
        _assert_state(fingers, _reference_state(refs), f"step {t}: finish({end})")
        assert not np.any(np.asarray(fingers.phase) == Phase.CONCAVE), "the machine knows no law"


@pytest.mark.parametrize("attempts", [3, 1, 0])
@settings(max_examples=60, deadline=None)
@given(steps=episodes())
def test_machine_matches_reference(attempts, steps):
    _run_both(steps, PARAMS.replace(recovery_attempts=float(attempts)))


# --------------------------------------------------------------------------------------
# Transitions one by one.

MOVE = np.array([[0.004, 0.0, 0.0], [0.0, -0.003, 0.002]])


def test_failed_probe_enters_recover_with_the_move_pending():
    f = TRANSITION(_fingers(Phase.CONVEX), _event(False, MOVE), PARAMS)
    np.testing.assert_array_equal(f.phase, Phase.RECOVER)
    np.testing.assert_array_equal(f.attempt, 0)
    np.testing.assert_array_equal(f.pending, MOVE)


def test_recovery_retries_the_failed_move_shorter_each_time_then_loses_the_contact():
    """SPEC §2's heuristics, as the defaults run them: after a failed probe a finger
    retries the move that failed, along it, first with half the step, each retry shorter
    than the last and the last a re-approach of its last good contact (no move), one a
    control step; when they are spent its contact is lost and it moves no more."""
    f = TRANSITION(_fingers(Phase.CONVEX), _event(False, MOVE), PARAMS)
    law_dx = np.full((K, 3), 9.0)  # ignored in RECOVER
    scales = []
    while np.all(np.asarray(f.phase) == Phase.RECOVER) and len(scales) < 10:
        np.testing.assert_array_equal(f.attempt, len(scales))
        cmd = np.asarray(COMMAND(f, law_dx))
        scale = (cmd * MOVE).sum(-1) / (MOVE * MOVE).sum(-1)
        np.testing.assert_allclose(cmd, scale[:, None] * MOVE, err_msg="along the failed move")
        scales.append(scale)
        f = TRANSITION(f, _event(False, cmd), PARAMS)
        np.testing.assert_array_equal(f.pending, MOVE, err_msg="the failed move is kept")
    scales = np.array(scales)  # (attempts, K)
    assert len(scales) == PARAMS.recovery_attempts, scales
    np.testing.assert_array_equal(scales[0], 0.5)  # half the step
    assert np.all(np.diff(scales, axis=0) < 0), scales  # each retry shorter
    np.testing.assert_array_equal(scales[-1], 0.0)  # the re-approach
    np.testing.assert_array_equal(f.phase, Phase.LOST)
    np.testing.assert_array_equal(COMMAND(f, law_dx), 0.0)


@pytest.mark.parametrize("attempts", [0, 1, 2])
def test_fewer_recovery_attempts_lose_the_contact_sooner(attempts):
    """`recovery_attempts` n: n retries (the first n factors), then the contact is lost;
    with 0 a failed probe loses it at once."""
    params = PARAMS.replace(recovery_attempts=float(attempts))
    f = TRANSITION(_fingers(Phase.CONVEX), _event(False, MOVE), params)
    law = np.full((K, 3), 9.0)
    for a in range(attempts):
        np.testing.assert_array_equal(f.phase, Phase.RECOVER)
        cmd = COMMAND(f, law)
        np.testing.assert_array_equal(cmd, RECOVERY_FACTORS[a] * MOVE, err_msg=f"attempt {a}")
        f = TRANSITION(f, _event(False, cmd), params)
    np.testing.assert_array_equal(f.phase, Phase.LOST)


@pytest.mark.parametrize("attempt", range(len(RECOVERY_FACTORS)))
def test_recover_touch_returns_to_contact(attempt):
    """A regained touch puts the finger back in contact: the controller's displacements
    run again (its belief is its own: `test_laws`)."""
    start = _fingers(Phase.RECOVER, attempt, MOVE)
    f = TRANSITION(start, _event(True, 0.5 * MOVE), PARAMS)
    np.testing.assert_array_equal(f.phase, Phase.CONVEX)
    np.testing.assert_array_equal(f.attempt, 0)
    np.testing.assert_array_equal(f.pending, 0.0)


@pytest.mark.parametrize("phase", [Phase.DONE, Phase.TIMEOUT, Phase.LOST])
@pytest.mark.parametrize("touched", [False, True])
def test_terminal_phases_stay(phase, touched):
    start = _fingers(phase, [0, 3], MOVE)
    f = TRANSITION(start, _event(touched, MOVE * 2), PARAMS)
    assert_tree_close(f, start, phase.name)
    np.testing.assert_array_equal(COMMAND(f, MOVE), 0.0)
    for done, timed_out in ((True, False), (False, True), (True, True)):
        ended = FINISH(f, jnp.asarray(done), jnp.asarray(timed_out))
        assert_tree_close(ended, start, f"{phase.name} finish")


@pytest.mark.parametrize("phase", [Phase.CONVEX, Phase.CONCAVE, Phase.RECOVER])
def test_finish_ends_every_searching_finger(phase):
    start = _fingers(phase, 0, MOVE)
    for done, timed_out, end in (
        (True, False, Phase.DONE),
        (False, True, Phase.TIMEOUT),
        (True, True, Phase.DONE),  # the done test passed on the last step: a success
        (False, False, phase),
    ):
        f = FINISH(start, jnp.asarray(done), jnp.asarray(timed_out))
        np.testing.assert_array_equal(f.phase, end)
        assert_tree_close(f._replace(phase=start.phase), start, "finish touches only phase")


def test_law_command_passes_the_law_through():
    dx = np.array([[1e-3, 2e-3, 3e-3], [-1e-3, 0.0, 5e-4]])
    for phase in (Phase.CONVEX, Phase.CONCAVE):
        np.testing.assert_array_equal(COMMAND(_fingers(phase, pending=MOVE), dx), dx)
    mixed = _fingers([Phase.CONVEX, Phase.DONE], pending=MOVE)
    np.testing.assert_array_equal(COMMAND(mixed, dx), [dx[0], [0.0, 0.0, 0.0]])


def test_init():
    f = machine.init(3, jnp.float32)
    np.testing.assert_array_equal(f.phase, Phase.CONVEX)
    np.testing.assert_array_equal(f.attempt, 0)
    assert f.pending.shape == (3, 3) and f.pending.dtype == jnp.float32


# --------------------------------------------------------------------------------------
# No re-tracing.


def _random_batch(rng, batch):
    fingers = Fingers(
        phase=jnp.asarray(rng.integers(0, len(Phase), (batch, K)), jnp.int32),
        attempt=jnp.asarray(rng.integers(0, 3, (batch, K)), jnp.int32),
        pending=jnp.asarray(rng.normal(size=(batch, K, 3)) * 1e-3),
    )
    event = Event(
        touched=jnp.asarray(rng.random((batch, K)) < 0.5),
        moved=jnp.asarray(rng.normal(size=(batch, K, 3)) * 1e-3),
    )
    return fingers, event


def test_jitted_transition_compiles_once():
    traces = []

    def per_trial(fingers, event, params):
        traces.append(None)
        return machine.transition(fingers, event, params)

    jitted = jax.jit(per_trial)
    rng = np.random.default_rng(0)
    for _ in range(4):
        fingers, event = jax.tree.map(lambda a: a[0], _random_batch(rng, 1))
        params = PARAMS.replace(recovery_attempts=float(rng.integers(0, 4)))
        jax.block_until_ready(jitted(fingers, event, params))
    assert len(traces) == 1
    assert jitted._cache_size() == 1


def test_jitted_vmapped_transition_traces_once_per_batch_size():
    traces = []

    def per_trial(fingers, event):
        traces.append(None)
        return machine.transition(fingers, event, PARAMS)

    batched = jax.jit(jax.vmap(per_trial))
    rng = np.random.default_rng(1)
    sizes = (1, 4, 7)
    for size in sizes:
        jax.block_until_ready(batched(*_random_batch(rng, size)))
    assert len(traces) == len(sizes)
    for _ in range(2):
        for size in sizes:
            jax.block_until_ready(batched(*_random_batch(rng, size)))
    assert len(traces) == len(sizes)
    assert batched._cache_size() == len(sizes)
