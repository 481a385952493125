"""The per-finger state machine of the grasp search (SPEC §2), as pure JAX.

Each finger is in one phase:

* `CONVEX`: in contact, the controller's displacements executed. The machine knows no
  law: `CONCAVE` is how a per-probe record shows a finger in contact whose controller
  says it is on its law for concave surfaces (`rollout.record_phase`);
* `RECOVER`: its last probe failed (no surface within reach of the approach, target out
  of reach, or a link would pass through the object); it retries with the heuristics
  of `params.RECOVERY_FACTORS`, one per control step, each costing the time of its
  motion;
* `DONE`: the grasp is found (every finger in contact, net force and moment small);
* `TIMEOUT`: the trial's time ran out;
* `LOST`: its recovery was exhausted: the contact is lost for good, and the trial ends.

A control step is `command` (what each finger does next, from the controller's
displacements) followed, once the probe has run, by `transition` (what the probe did to
each finger). The machine is the same for every controller (`laws.Controller`): the
controller decides each finger's displacement and keeps its own belief; the machine
runs the recovery and the ends.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hgjax.names import Phase  # the phases, as the record's `phase` column holds them
from hgjax.trial.params import RECOVERY_FACTORS, ControllerParams


class Fingers(NamedTuple):
    """The machine's state of k fingers (the controller keeps its own)."""

    phase: jnp.ndarray  # (k,) int32, a `Phase`
    attempt: jnp.ndarray  # (k,) int32, recovery attempts used so far
    pending: jnp.ndarray  # (k, 3) the displacement that failed, retried in RECOVER


class Event(NamedTuple):
    """What one probe told each of k fingers."""

    touched: jnp.ndarray  # (k,) bool, the probe ended on the surface, reachable, links clear
    moved: jnp.ndarray  # (k, 3) the displacement that was commanded


def init(k: int, dtype=jnp.float32) -> Fingers:
    """Every finger in contact after the first touch."""
    return Fingers(
        phase=jnp.full((k,), Phase.CONVEX, jnp.int32),
        attempt=jnp.zeros((k,), jnp.int32),
        pending=jnp.zeros((k, 3), dtype),
    )


def command(fingers: Fingers, dx_law: jnp.ndarray) -> jnp.ndarray:
    """The displacement each finger executes next (k, 3); zero for terminal fingers."""
    factors = jnp.asarray(RECOVERY_FACTORS, dx_law.dtype)
    a = jnp.clip(fingers.attempt, 0, len(RECOVERY_FACTORS) - 1)
    retry = factors[a][:, None] * fingers.pending
    in_law = fingers.phase <= Phase.CONCAVE
    return jnp.where(
        in_law[:, None], dx_law, jnp.where((fingers.phase == Phase.RECOVER)[:, None], retry, 0.0)
    )


def active(fingers: Fingers) -> jnp.ndarray:
    """Fingers that probe this step (k,): in a law phase or RECOVER."""
    return fingers.phase <= Phase.RECOVER


def in_contact(fingers: Fingers) -> jnp.ndarray:
    """Fingers whose current contact is good (k,)."""
    return (fingers.phase == Phase.CONVEX) | (fingers.phase == Phase.CONCAVE)


def _finger_transition(f: Fingers, touched, moved, params: ControllerParams) -> Fingers:
    """One finger's transition, chosen by `lax.switch` on its phase."""

    def in_law(f):
        failed = jnp.where(params.recovery_attempts > 0, Phase.RECOVER, Phase.LOST)
        lost = Fingers(failed.astype(jnp.int32), jnp.int32(0), moved)
        kept = Fingers(f.phase, jnp.int32(0), f.pending)
        return jax.tree.map(lambda a, b: jnp.where(touched, a, b), kept, lost)

    def recover(f):
        back = Fingers(jnp.int32(Phase.CONVEX), jnp.int32(0), jnp.zeros_like(f.pending))
        attempt = f.attempt + 1
        exhausted = attempt >= jnp.minimum(params.recovery_attempts, len(RECOVERY_FACTORS))
        phase = jnp.where(exhausted, Phase.LOST, Phase.RECOVER).astype(jnp.int32)
        again = Fingers(phase, attempt, f.pending)
        return jax.tree.map(lambda a, b: jnp.where(touched, a, b), back, again)

    def stay(f):
        return f

    return jax.lax.switch(f.phase, (in_law, in_law, recover, stay, stay, stay), f)


def transition(fingers: Fingers, event: Event, params: ControllerParams) -> Fingers:
    """Every active finger's next state after a probe.

    Args:
      fingers: current state of k fingers.
      event: what the probe found for each finger.
      params: `recovery_attempts`.
    """
    step = jax.vmap(lambda f, t, m: _finger_transition(f, t, m, params))
    return step(fingers, event.touched, event.moved)


def finish(fingers: Fingers, done: jnp.ndarray, timed_out: jnp.ndarray) -> Fingers:
    """Trial-level ends: the done test passed (all to DONE) or time ran out (TIMEOUT)."""
    phase = jnp.where(done, Phase.DONE, jnp.where(timed_out, Phase.TIMEOUT, fingers.phase))
    return fingers._replace(
        phase=jnp.where(active(fingers), phase, fingers.phase).astype(jnp.int32)
    )
