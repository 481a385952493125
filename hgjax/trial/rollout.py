"""A grasp-search trial as one pure JAX function, batched over trials with `jax.vmap`.

A trial: the open hand closes until both fingertips touch the object; then, probe
after probe, the control law moves the contacts and the state machine follows what
each probe found, until the grasp is done, a contact is lost for good, or the
simulated time passes `t_max`. Everything a sweep varies — object pose, step size,
controller, seed, the object itself — is a per-trial input: the rollout takes every
object of a sweep at once (`geometry.stack`, padded to one triangle count) and each
trial picks its own, so one compile serves a whole sweep and one batch may mix objects.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hgjax.trial import controller, machine
from hgjax.trial.geometry import Triangles, quat_to_mat
from hgjax.trial.kinematics import Hand
from hgjax.trial.machine import Fingers, Phase
from hgjax.trial.params import ControllerParams
from hgjax.trial.probe import Pose, first_touch, probe

HISTORY = 16
"""Probes of contact history kept to tell a settled search from cycling at timeout."""
SETTLED_STEPS = 1.0
"""At timeout, a search whose contacts all stayed within this many step sizes of their
mean position over the last HISTORY probes had settled at an equilibrium (above the done
thresholds: `timeout_equilibrium`); otherwise it was still cycling. With a fixed step a
settled search does not stop: it jitters about its equilibrium, a contact alternating
between points about one step apart (half a step from their mean), or three or four
(up to about a step from it). A search that wanders farther is cycling."""


class Status(enum.IntEnum):
    RUNNING = 0
    DONE = 1
    TIMEOUT = 2
    LOST = 3
    UNREACHABLE = 4
    NONFINITE = 5


OUTCOMES = (
    "done",
    "timeout_equilibrium",
    "timeout_cycling",
    "lost_contact",
    "unreachable",
    "nonfinite",
)
NO_OUTCOME = -1
"""`Result.outcome` of a trial still running: only `trace` with too few probes gives it."""


class TrialInputs(NamedTuple):
    """Per-trial inputs; batch them along a leading axis."""

    quat: jnp.ndarray  # (4,) object orientation, wxyz
    pos: jnp.ndarray  # (3,) object position, m
    step_size: jnp.ndarray  # () m
    switching: jnp.ndarray  # () bool: switching controller, else convex-only
    seed: jnp.ndarray  # (2,) uint32: this trial's 64-bit seed, low word first (sensing noise)
    obj: jnp.ndarray  # () int32: the trial's object, an index into the rollout's `objects`


class Trial(NamedTuple):
    """State of one trial between probes (k fingers)."""

    q: jnp.ndarray  # (nq,) joint angles, rad
    x: jnp.ndarray  # (k, 3) current contacts, m
    n: jnp.ndarray  # (k, 3) sensed outward normals at them
    fingers: Fingers
    t: jnp.ndarray  # () simulated time, s
    probes: jnp.ndarray  # () int32 control steps taken
    recoveries: jnp.ndarray  # () int32 failed probes (each starts or continues a recovery)
    status: jnp.ndarray  # () int32, a `Status`
    key: jnp.ndarray  # PRNG key of the sensing noise
    history: jnp.ndarray  # (HISTORY, k, 3) latest contacts, a ring buffer


class Result(NamedTuple):
    """What a finished trial reports."""

    outcome: jnp.ndarray  # () int32 index into OUTCOMES, or NO_OUTCOME
    time_s: jnp.ndarray  # () simulated seconds
    n_probes: jnp.ndarray  # () int32
    recoveries: jnp.ndarray  # () int32
    force_residual: jnp.ndarray  # () |f_n| at the end
    moment_residual: jnp.ndarray  # () |m_n| at the end, m
    spread_steps: jnp.ndarray  # () `spread` of the last HISTORY contacts, in step sizes
    x: jnp.ndarray  # (k, 3) final contacts, m
    n: jnp.ndarray  # (k, 3) final sensed normals


def _sense(key, n, params: ControllerParams):
    """Sensed normals: the true ones turned by Gaussian angular noise (off when 0)."""
    noisy = n + params.noise_rad * jax.random.normal(key, n.shape, n.dtype)
    return controller.unit_normals(noisy, params.eps)


def noise_key(seed: jnp.ndarray) -> jnp.ndarray:
    """The PRNG key of a trial's sensing noise from its seed words (2,) uint32."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(0), seed[0]), seed[1])


def seed_words(seed) -> jnp.ndarray:
    """A 64-bit integer seed (or an array of them) as uint32 words (..., 2), low first."""
    seed = np.asarray(seed, np.int64).astype(np.uint64)
    return np.stack([seed & np.uint64(0xFFFFFFFF), seed >> np.uint64(32)], axis=-1).astype(
        np.uint32
    )


def _trial_params(params: ControllerParams, inputs: TrialInputs) -> ControllerParams:
    return params.replace(step_size=inputs.step_size, switching=inputs.switching)


def _pose(inputs: TrialInputs) -> Pose:
    return Pose(rot=quat_to_mat(inputs.quat), pos=inputs.pos, obj=inputs.obj)


def _elapsed(path, move, params):
    """Time of one control step: fingers move together, the slowest sets the pace."""
    return jnp.max(jnp.where(move, path / params.speed + params.dwell, 0.0))


def _finite(*trees):
    leaves = [leaf for tree in trees for leaf in jax.tree.leaves(tree)]
    return jnp.all(
        jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in leaves if leaf.dtype.kind == "f"])
    )


def _grasped(fingers: Fingers, x, n, params):
    return jnp.all(machine.in_contact(fingers)) & controller.is_done(x, n, params)


def init(hand: Hand, objects: Triangles, inputs: TrialInputs, params: ControllerParams) -> Trial:
    """The trial after the first touch.

    objects: every object a batch may hold, stacked (`geometry.stack`); the trial's is
    `objects[inputs.obj]`. The same holds for every function below that takes them.
    """
    params = _trial_params(params, inputs)
    pose = _pose(inputs)
    touch, clear = first_touch(hand, objects, pose, params)
    key, sub = jax.random.split(noise_key(inputs.seed))
    n = _sense(sub, touch.n, params)
    k = touch.x.shape[0]
    fingers = machine.init(k, touch.x.dtype)
    started = clear & jnp.all(touch.ok)
    done = started & _grasped(fingers, touch.x, n, params)
    status = jnp.where(started, jnp.where(done, Status.DONE, Status.RUNNING), Status.UNREACHABLE)
    fingers = machine.finish(fingers, done, ~started)
    return Trial(
        q=touch.q,
        x=touch.x,
        n=n,
        fingers=fingers,
        t=_elapsed(touch.path, jnp.ones(k, bool), params),
        probes=jnp.int32(0),
        recoveries=jnp.int32(0),
        status=status.astype(jnp.int32),
        key=key,
        history=jnp.broadcast_to(touch.x, (HISTORY,) + touch.x.shape),
    )


def step(
    hand: Hand, objects: Triangles, inputs: TrialInputs, params: ControllerParams, s: Trial
) -> Trial:
    """One control step: the law, one probe per active finger, the state machine."""
    params = _trial_params(params, inputs)
    dx = machine.command(s.fingers, controller.displacements(s.x, s.n, s.fingers.concave, params))
    move = machine.active(s.fingers)
    touch = probe(hand, objects, _pose(inputs), s.q, s.x, s.n, dx, move, params)
    key, sub = jax.random.split(s.key)
    n = jnp.where(touch.ok[:, None], _sense(sub, touch.n, params), s.n)
    sigma = controller.curvature_signal(s.x, s.n, touch.x, n)
    fingers = machine.transition(s.fingers, machine.Event(touch.ok, sigma, dx), params)
    t = s.t + _elapsed(touch.path, move, params)
    done = _grasped(fingers, touch.x, n, params)
    lost = jnp.any(fingers.phase == Phase.TIMEOUT)
    timed_out = t >= params.t_max
    fingers = machine.finish(fingers, done, timed_out)
    status = jnp.where(
        done,
        Status.DONE,
        jnp.where(lost, Status.LOST, jnp.where(timed_out, Status.TIMEOUT, Status.RUNNING)),
    )
    new = Trial(
        q=touch.q,
        x=touch.x,
        n=n,
        fingers=fingers,
        t=t,
        probes=s.probes + 1,
        recoveries=s.recoveries + jnp.sum(move & ~touch.ok).astype(jnp.int32),
        status=status.astype(jnp.int32),
        key=key,
        history=s.history.at[s.probes % HISTORY].set(touch.x),
    )
    # A state that went non-finite is kept as it was before, marked, and never a success.
    return jax.lax.cond(
        _finite(new.q, new.x, new.n, new.t),
        lambda: new,
        lambda: s._replace(status=jnp.int32(Status.NONFINITE)),
    )


def spread(history):
    """How far the contacts strayed from their mean position: max over probes and fingers
    of |x − mean x| for a history (P, k, 3) of contacts, m. NumPy or JAX arrays."""
    return jnp.max(jnp.linalg.norm(history - jnp.mean(history, axis=0), axis=-1))


def settled(spread_steps):
    """Whether a search that timed out had settled (`SETTLED_STEPS`)."""
    return spread_steps <= SETTLED_STEPS


def result(s: Trial, inputs: TrialInputs, params: ControllerParams) -> Result:
    f_n, m_n = controller.net_wrench(s.x, s.n)
    spread_steps = spread(s.history) / inputs.step_size
    by_status = jnp.array([NO_OUTCOME, 0, 1, 3, 4, 5], jnp.int32)  # Status -> OUTCOMES index
    cycling = (s.status == Status.TIMEOUT) & ~settled(spread_steps)
    outcome = by_status[s.status] + jnp.where(cycling, 1, 0)
    return Result(
        outcome=outcome.astype(jnp.int32),
        time_s=s.t,
        n_probes=s.probes,
        recoveries=s.recoveries,
        force_residual=jnp.linalg.norm(f_n),
        moment_residual=jnp.linalg.norm(m_n),
        spread_steps=spread_steps,
        x=s.x,
        n=s.n,
    )


def simulate(
    hand: Hand, objects: Triangles, inputs: TrialInputs, params: ControllerParams
) -> Result:
    """One whole trial, from the open hand to its outcome."""
    s = init(hand, objects, inputs, params)
    s = jax.lax.while_loop(
        lambda s: s.status == Status.RUNNING,
        lambda s: step(hand, objects, inputs, params, s),
        s,
    )
    return result(s, inputs, params)


class Record(NamedTuple):
    """Per-probe record of one trial for replay (P probes; frozen after the end)."""

    x: jnp.ndarray  # (P, k, 3)
    n: jnp.ndarray  # (P, k, 3)
    phase: jnp.ndarray  # (P, k) int32
    force_residual: jnp.ndarray  # (P,)
    moment_residual: jnp.ndarray  # (P,)
    t: jnp.ndarray  # (P,)
    status: jnp.ndarray  # (P,) int32


def trace(
    hand: Hand, objects: Triangles, inputs: TrialInputs, params: ControllerParams, probes: int
):
    """A trial with its whole per-probe record: (Result, Record), record index 0 = first touch.

    `probes` must be at least `max_probes(params)` for the trial to finish inside the
    record; a trial still running at the end has outcome `NO_OUTCOME` (status RUNNING).
    """

    def snap(s: Trial):
        f_n, m_n = controller.net_wrench(s.x, s.n)
        return (
            s.x,
            s.n,
            s.fingers.phase,
            jnp.linalg.norm(f_n),
            jnp.linalg.norm(m_n),
            s.t,
            s.status,
        )

    def body(s, _):
        s = jax.lax.cond(
            s.status == Status.RUNNING, lambda: step(hand, objects, inputs, params, s), lambda: s
        )
        return s, snap(s)

    s0 = init(hand, objects, inputs, params)
    s, rec = jax.lax.scan(body, s0, None, length=probes)
    rec = [jnp.concatenate([a[None], b]) for a, b in zip(snap(s0), rec, strict=True)]
    return result(s, inputs, params), Record(*rec)


def max_probes(params: ControllerParams) -> int:
    """An upper bound on the probes of any trial: each costs at least one dwell."""
    return int(params.t_max / params.dwell) + 1


def batch(hand: Hand, objects: Triangles, inputs: TrialInputs, params: ControllerParams) -> Result:
    """`simulate` over a batch of trials (leading axis of `inputs`)."""
    return jax.vmap(simulate, in_axes=(None, None, 0, None))(hand, objects, inputs, params)


batch_jit = jax.jit(batch)

SEGMENT = 16
"""Probes a `pool` steps between looks at which lanes are free."""
REFILL_FRACTION = 0.25
"""A `pool` refills its lanes once at least this share of them is free (or none runs)."""


def _empty_lanes(hand, objects, inputs, params, lanes: int) -> Trial:
    """`lanes` Trial states holding no trial (status DONE, so never stepped)."""
    one = jax.tree.map(lambda a: a[0], inputs)
    shape = jax.eval_shape(init, hand, objects, one, params)

    def zeros(a):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            data = jax.eval_shape(jax.random.key_data, a)
            return jax.random.wrap_key_data(jnp.zeros((lanes,) + data.shape, data.dtype))
        return jnp.zeros((lanes,) + a.shape, a.dtype)

    s = jax.tree.map(zeros, shape)
    return s._replace(status=jnp.full(lanes, Status.DONE, jnp.int32))


def pool(
    hand: Hand,
    objects: Triangles,
    inputs: TrialInputs,
    params: ControllerParams,
    lanes: int,
    segment: int = SEGMENT,
    count: jnp.ndarray | int | None = None,
) -> Result:
    """`batch` of N trials stepped on `lanes` lanes: a lane whose trial ends takes the next.

    With `batch`, every lane of a batch is stepped until its slowest trial ends; on a
    device whose cost grows with the lanes (a CPU, a GPU at large batch) the finished
    ones are paid for. Here lanes are stepped `segment` probes at a time; after each
    segment, once `REFILL_FRACTION` of the lanes are free, the finished trials' results
    are written out and the free lanes start the next trials of the queue (their first
    touch). Each trial still goes init, then step until it ends, exactly as in
    `simulate`, so the results are those of `batch`.

    count: how many of the N trials to run (may be traced; default all): the first
    `count`, the rest being padding that fills a compiled size. Their rows of the result
    are zeros.
    """
    n = inputs.step_size.shape[0]
    count = jnp.int32(n) if count is None else jnp.clip(count, 0, n).astype(jnp.int32)
    advance = jax.vmap(lambda i, s: step(hand, objects, i, params, s))
    start = jax.vmap(lambda i: init(hand, objects, i, params))
    finish = jax.vmap(lambda s, i: result(s, i, params))
    take = lambda tree, idx: jax.tree.map(lambda a: a[idx], tree)  # noqa: E731
    s0 = _empty_lanes(hand, objects, inputs, params, lanes)
    out = jax.tree.map(
        lambda a: jnp.zeros((n,) + a.shape[1:], a.dtype),
        jax.eval_shape(finish, s0, take(inputs, jnp.zeros(lanes, jnp.int32))),
    )

    def write(out, s, trial, which):
        """Results of the lanes in `which` into their trials' rows of `out`."""
        res = finish(s, take(inputs, jnp.maximum(trial, 0)))
        rows = jnp.where(which & (trial >= 0), trial, n)  # row n: dropped
        return jax.tree.map(lambda o, r: o.at[rows].set(r, mode="drop"), out, res)

    def refill(carry):
        s, trial, queued, out = carry
        free = s.status != Status.RUNNING
        out = write(out, s, trial, free)
        cand = queued + jnp.cumsum(free, dtype=jnp.int32) - 1
        new = free & (cand < count)
        trial = jnp.where(new, cand, jnp.where(free, -1, trial))
        fresh = start(take(inputs, jnp.maximum(trial, 0)))
        s = _where_lanes(new, fresh, s)
        return s, trial, jnp.minimum(queued + jnp.sum(free, dtype=jnp.int32), count), out

    def run_segment(s, trial):
        def body(c):
            s, k = c
            running = s.status == Status.RUNNING
            moved = advance(take(inputs, jnp.maximum(trial, 0)), s)
            return _where_lanes(running, moved, s), k + 1

        def more(c):
            return (c[1] < segment) & jnp.any(c[0].status == Status.RUNNING)

        return jax.lax.while_loop(more, body, (s, jnp.int32(0)))[0]

    def body(carry):
        s, trial, queued, out = carry
        free = s.status != Status.RUNNING
        need = (queued < count) & ((jnp.mean(free) >= REFILL_FRACTION) | jnp.all(free))
        s, trial, queued, out = jax.lax.cond(need, refill, lambda c: c, (s, trial, queued, out))
        return run_segment(s, trial), trial, queued, out

    def more(carry):
        s, _, queued, _ = carry
        return (queued < count) | jnp.any(s.status == Status.RUNNING)

    carry = (s0, jnp.full(lanes, -1, jnp.int32), jnp.int32(0), out)
    s, trial, _, out = jax.lax.while_loop(more, body, carry)
    return write(out, s, trial, jnp.ones(lanes, bool))


def _where_lanes(mask, a, b):
    """Per lane (mask (L,)), the lane of pytree a where mask holds, else that of b."""

    def pick(x, y):
        return jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y)

    return jax.tree.map(pick, a, b)
