"""A grasp controller as data: a NamedTuple of pure functions, as optax's transformations.

    law = Controller(init, update, params=None, concave=None)

* `init(params) -> state`: one finger's state at the first touch, a pytree of arrays
  (a belief, a counter); every finger gets its own copy, so the state a trial keeps has
  a leading finger axis, (k, ...).
* `update(sensed, state, params) -> (dx, state)`: at the start of every control step,
  from what the fingers sensed (`Sensed`: the latest touch and the one before), the
  fingers' states (k, ...) and the parameters: the displacement of each finger's probe
  about to run, dx (k, 3) in metres, and the new states. It runs for one trial (no
  batch axis) under `jit` and `vmap`, and must be pure: the per-probe record asks it
  again for `concave`.
* `params`: the controller's own parameters, any pytree (default None), the same for
  every trial.
* `concave(state) -> (k,) bool` (optional): the fingers on a law for concave surfaces;
  the per-probe record shows them in the CONCAVE phase (default: none).

The controller decides where each finger goes next, and keeps its own belief. The state
machine (`machine`) stays hgjax's and is the same for every controller: a finger whose
probe fails retries the failed displacement shorter (RECOVER), the controller's
displacement for it unused until it touches again; the trial ends DONE, TIMEOUT or LOST
as for the built-ins. `convex` and `switching` below are the study's two controllers written this
way; `hgjax.reference.law` has their NumPy twins.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from hgjax.trial import controller
from hgjax.trial.params import ControllerParams


class Sensed(NamedTuple):
    """What a controller's `update` sees, for k fingers of one trial."""

    x: jnp.ndarray  # (k, 3) contacts, m (world): a finger whose probe failed keeps its last
    n: jnp.ndarray  # (k, 3) sensed outward unit normals there
    x_prev: jnp.ndarray  # (k, 3) contacts before the latest probe (x itself at the first step)
    n_prev: jnp.ndarray  # (k, 3) normals before the latest probe (n itself at the first step)
    touched: jnp.ndarray  # (k,) bool: in contact, its latest probe (or first touch) touched
    phase: jnp.ndarray  # (k,) int32 `machine.Phase`: CONVEX in contact, RECOVER retrying
    probes: jnp.ndarray  # () int32 probes so far, 0 at the first step
    step_size: jnp.ndarray  # () the trial's step size, m
    settings: ControllerParams  # the run's parameters (beta, gamma, a1, a2, eps, tau_f, ...)


class Controller(NamedTuple):
    """A grasp controller: pure functions and its parameters (module docstring)."""

    init: Callable[[Any], Any]
    """init(params) -> one finger's state (a pytree of arrays)."""
    update: Callable[[Sensed, Any, Any], tuple[jnp.ndarray, Any]]
    """update(sensed, state, params) -> (dx (k, 3), state), state with a finger axis k."""
    params: Any = None
    """The controller's own parameters, a pytree."""
    concave: Callable[[Any], jnp.ndarray] | None = None
    """concave(state) -> (k,) bool: which fingers the record shows in the CONCAVE phase."""


def finger_states(law: Controller, params, k: int):
    """The state of k fingers at the first touch: `law.init(params)` given to each, (k, ...)."""
    one = law.init(params)
    return jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (k, *jnp.shape(a))), one)


def concave_of(law: Controller, state, k: int) -> jnp.ndarray:
    """The fingers (k,) that `law` reports on its concave law, none if it reports nothing."""
    if law.concave is None:
        return jnp.zeros((k,), bool)
    return jnp.broadcast_to(jnp.asarray(law.concave(state), bool), (k,))


# --------------------------------------------------------------------------- built-ins


class Learning(NamedTuple):
    """The built-ins' own parameter: the one thing that tells them apart."""

    learns: Any  # () bool: the curvature estimate updates the belief (switching), or not


def _believe_convex(params) -> jnp.ndarray:
    return jnp.bool_(False)


def _believed(concave):
    return concave


def _update(sensed: Sensed, concave, params: Learning):
    """The law of SPEC §1 on each finger's curvature belief (True: concave). A switching
    controller's belief follows σ of each new touch (a failed probe teaches nothing);
    a convex-only one's never leaves convex."""
    sigma = controller.curvature_signal(sensed.x_prev, sensed.n_prev, sensed.x, sensed.n)
    learned = jnp.where(
        sensed.touched, controller.update_belief(concave, sigma, sensed.settings), concave
    )
    concave = jnp.where(params.learns, learned, concave)
    dx = controller.displacements(sensed.x, sensed.n, concave, sensed.step_size, sensed.settings)
    return dx, concave


convex = Controller(_believe_convex, _update, Learning(learns=False), _believed)
"""The convex-only controller (SPEC §1): the classic gradient-descent grasp law."""
switching = Controller(_believe_convex, _update, Learning(learns=True), _believed)
"""The switching controller (SPEC §1): the convex or the concave force law per finger,
chosen by its on-line curvature estimate with thresholds `settings.a1`, `settings.a2`.
The same functions as `convex`, another parameter: one program runs both as one law
(`rollout.control`)."""
BUILTINS = (convex, switching)
"""The built-in controllers, in the order of `hgjax.names.CONTROLLERS`."""
