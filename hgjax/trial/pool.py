"""The lane pool: N trials stepped on L lanes, a lane whose trial ends taking the next.

`rollout.batch` steps every lane of a batch until its slowest trial ends; on a device
whose cost grows with the lanes (a CPU, a GPU at large batch) the finished ones are paid
for. A pool steps L lanes `segment` probes at a time; after each segment, once
`REFILL_FRACTION` of the lanes are free, the finished trials' results are written out and
the free lanes start the next trials of the queue (`rollout.fresh`: their first touch is
their first steps). Each trial goes `fresh`, then `step` until it ends, exactly as in
`rollout.simulate`, so the results are those of `rollout.batch`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hgjax.names import Outcome
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from hgjax.trial.rollout import WIDTH, Result, Trial, TrialInputs, finish, fresh, running, step

SEGMENT = 16
"""Probes a `pool` steps between looks at which lanes are free."""
REFILL_FRACTION = 0.25
"""A `pool` refills its lanes once at least this share of them is free (or none runs)."""


def _empty_lanes(shape: Trial) -> Trial:
    """Trial states of the shapes `shape` (lanes, ...) holding no trial (ended DONE, so
    never stepped)."""

    def zeros(a):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            data = jax.eval_shape(jax.random.key_data, a)
            return jax.random.wrap_key_data(jnp.zeros(data.shape, data.dtype))
        return jnp.zeros(a.shape, a.dtype)

    s = jax.tree.map(zeros, shape)
    return s._replace(outcome=jnp.full(s.outcome.shape, Outcome.DONE, jnp.int32))


def pool(
    model: Model,
    params: ControllerParams,
    inputs: TrialInputs,
    lanes: int,
    segment: int = SEGMENT,
    count: jnp.ndarray | int | None = None,
) -> Result:
    """`rollout.batch` of the N trials of `inputs` stepped on `lanes` lanes.

    count: how many of the N trials to run (may be traced; default all): the first
    `count`, the rest being padding that fills a compiled size. Their rows of the result
    are zeros.
    """
    lanes = max(lanes, WIDTH)  # a narrower program rounds otherwise (`rollout.WIDTH`)
    n = inputs.step_size.shape[0]
    count = jnp.int32(n) if count is None else jnp.clip(count, 0, n).astype(jnp.int32)
    advance = jax.vmap(lambda i, s: step(model, params, i, s))
    # Jitted so that the shapes of its states and the refills' trials come from one trace
    # of `fresh` (the jit's cache), not two.
    start = jax.jit(jax.vmap(lambda i: fresh(model, params, i)))
    done = jax.vmap(lambda i, s: finish(model, params, i, s))
    take = lambda tree, idx: jax.tree.map(lambda a: a[idx], tree)  # noqa: E731
    s0 = _empty_lanes(jax.eval_shape(start, take(inputs, jnp.zeros(lanes, jnp.int32))))
    out = jax.tree.map(
        lambda a: jnp.zeros((n,) + a.shape[1:], a.dtype),
        jax.eval_shape(done, take(inputs, jnp.zeros(lanes, jnp.int32)), s0),
    )

    def write(out, s, trial, which):
        """Results of the lanes in `which` into their trials' rows of `out`."""
        res = done(take(inputs, jnp.maximum(trial, 0)), s)
        rows = jnp.where(which & (trial >= 0), trial, n)  # row n: dropped
        return jax.tree.map(lambda o, r: o.at[rows].set(r, mode="drop"), out, res)

    def refill(carry):
        s, trial, queued, out = carry
        free = ~running(s)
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
            live = running(s)
            moved = advance(take(inputs, jnp.maximum(trial, 0)), s)
            return _where_lanes(live, moved, s), k + 1

        def more(c):
            return (c[1] < segment) & jnp.any(running(c[0]))

        return jax.lax.while_loop(more, body, (s, jnp.int32(0)))[0]

    def body(carry):
        s, trial, queued, out = carry
        free = ~running(s)
        wanted = (queued < count) & (jnp.mean(free) >= REFILL_FRACTION)
        # Every lane free: the queue's next trials start, or (none left) the last results
        # are written, in the one refill.
        need = wanted | jnp.all(free)
        s, trial, queued, out = jax.lax.cond(need, refill, lambda c: c, (s, trial, queued, out))
        return run_segment(s, trial), trial, queued, out

    def more(carry):
        _, trial, queued, _ = carry
        # A lane holds a trial (running, or ended and not yet written) while its index is
        # set: every running lane's is.
        return (queued < count) | jnp.any(trial >= 0)

    carry = (s0, jnp.full(lanes, -1, jnp.int32), jnp.int32(0), out)
    return jax.lax.while_loop(more, body, carry)[3]


def _where_lanes(mask, a, b):
    """Per lane (mask (L,)), the lane of pytree a where mask holds, else that of b."""

    def pick(x, y):
        return jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y)

    return jax.tree.map(pick, a, b)
