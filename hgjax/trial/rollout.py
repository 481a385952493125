"""A grasp-search trial as one pure JAX function, batched over trials with `jax.vmap`.

A trial: the open hand closes until both fingertips touch the object; then, probe
after probe, the trial's controller (`laws.Controller`) reads what the fingers sensed
and says where each goes next, and the state machine follows what each probe found,
until the grasp is done, a contact is lost for good, or the simulated time passes
`t_max`. Every function reads `(model, params, inputs, state)`: the model
(`model.Model`: the hand, every object of a sweep, the cast, every controller), the
parameters the batch shares, the trial's own inputs (pose, step size, controller, seed,
object), and its state; so one compile serves a whole sweep and one batch may mix
objects and controllers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hgjax.names import Outcome
from hgjax.trial import controller, laws, machine, physics, probe, sensing
from hgjax.trial.geometry import quat_to_mat
from hgjax.trial.machine import Fingers, Phase
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from hgjax.trial.probe import Contact, Pose

if TYPE_CHECKING:
    from mujoco import mjx

WIDTH = 2
"""Trials a compiled trial program steps side by side, at least (the lane pool's lanes
on a device, a batch, a replay). XLA drops a batch axis of one, and the program it then
compiles rounds some floats otherwise: on an AVX2 CPU the study's concave-cube trial
8799 ended TIMEOUT_CYCLING alone or on a 1-lane pool, and TIMEOUT_EQUILIBRIUM in a
batch of 12 and on pools of 2, 3 and 5 lanes (PERFORMANCE.md v25)."""
HISTORY = 16
"""Probes of contact history kept to tell a settled search from cycling at timeout."""
SETTLED_STEPS = 1.0
"""At timeout, a search whose contacts all stayed within this many step sizes of their
mean position over the last HISTORY probes had settled at an equilibrium (above the done
thresholds: `timeout_equilibrium`); otherwise it was still cycling. With a fixed step a
settled search does not stop: it jitters about its equilibrium, a contact alternating
between points about one step apart (half a step from their mean), or three or four
(up to about a step from it). A search that wanders farther is cycling."""


class TrialInputs(NamedTuple):
    """Per-trial inputs; batch them along a leading axis."""

    quat: jnp.ndarray  # (4,) object orientation, wxyz
    pos: jnp.ndarray  # (3,) object position, m
    step_size: jnp.ndarray  # () the law's fixed contact displacement, m
    controller: jnp.ndarray  # () int32: the trial's controller, an index into model.controllers
    seed: jnp.ndarray  # (2,) uint32: this trial's 64-bit seed, low word first (sensing noise)
    obj: jnp.ndarray  # () int32: the trial's object, an index into the model's stack


class Trial(NamedTuple):
    """State of one trial between probes (k fingers)."""

    at: Contact  # joint angles, contacts and the sensed normals there
    fingers: Fingers
    law: tuple  # every controller's finger states (k, ...), in the order of model.controllers
    x_prev: jnp.ndarray  # (k, 3) contacts before the latest probe
    n_prev: jnp.ndarray  # (k, 3) sensed normals before the latest probe
    t: jnp.ndarray  # () simulated time, s
    probes: jnp.ndarray  # () int32 control steps taken
    recoveries: jnp.ndarray  # () int32 failed probes (each starts or continues a recovery)
    outcome: jnp.ndarray  # () int32 `Outcome`: RUNNING until the trial ends (see `result`)
    key: jnp.ndarray  # PRNG key of the sensing noise
    history: jnp.ndarray  # (HISTORY, k, 3) latest contacts, a ring buffer
    stage: jnp.ndarray  # () int32 `probe.OPEN`, `CLOSE` or `SEARCH`: what its next step does
    clear: jnp.ndarray  # () bool the open hand's links miss the object (known after OPEN)


class Result(NamedTuple):
    """What a finished trial reports."""

    outcome: jnp.ndarray  # () int32 `Outcome` (RUNNING: a `trace` too short to end it)
    time_s: jnp.ndarray  # () simulated seconds
    n_probes: jnp.ndarray  # () int32
    recoveries: jnp.ndarray  # () int32
    force_residual: jnp.ndarray  # () |f_n| at the end
    moment_residual: jnp.ndarray  # () |m_n| at the end, m
    spread_steps: jnp.ndarray  # () `spread` of the last HISTORY contacts, in step sizes
    x: jnp.ndarray  # (k, 3) final contacts, m
    n: jnp.ndarray  # (k, 3) final sensed normals
    held: jnp.ndarray | None = None  # () bool, physics sensing only: a done grasp held the
    # released object against every push (`physics.hold`); None in geometric sensing


def _pose(inputs: TrialInputs) -> Pose:
    return Pose(rot=quat_to_mat(inputs.quat), pos=inputs.pos, obj=inputs.obj)


def _elapsed(touch: probe.Touch, move, params):
    """Time of one control step: the physics simulation's where it ran one, else the
    time model's, where the fingers move together and the slowest sets the pace."""
    if touch.time is not None:
        return touch.time
    return jnp.max(jnp.where(move, touch.path / params.speed + params.dwell, 0.0))


def _finite(*trees):
    leaves = [leaf for tree in trees for leaf in jax.tree.leaves(tree)]
    return jnp.all(
        jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in leaves if leaf.dtype.kind == "f"])
    )


def _grasped(fingers: Fingers, x, n, params):
    return jnp.all(machine.in_contact(fingers)) & controller.is_done(x, n, params)


def _sensed(params: ControllerParams, inputs: TrialInputs, s: Trial) -> laws.Sensed:
    """What the controller sees at the start of a control step."""
    return laws.Sensed(
        x=s.at.x,
        n=s.at.n,
        x_prev=s.x_prev,
        n_prev=s.n_prev,
        touched=machine.in_contact(s.fingers),
        phase=s.fingers.phase,
        probes=s.probes,
        step_size=inputs.step_size,
        settings=params,
    )


def control(model: Model, params: ControllerParams, inputs: TrialInputs, s: Trial):
    """The trial's controller on what its fingers sensed: the displacements of their next
    probe (k, 3), every controller's states (the trial's own updated, the rest kept) and
    the fingers it says are on its concave law (k,).

    One program runs every controller of the model: `lax.switch` on the trial's picks
    its law. Controllers that share their functions (`convex` and `switching`; one law at
    several parameter values) are one law, whose parameters and state are chosen per
    trial as data: batched, each law runs once however many controllers share it, and a
    program of the built-ins alone computes the same floats as one law.
    """
    sensed = _sensed(params, inputs, s)
    k = sensed.x.shape[0]
    groups = _shared_laws(model, s.law)
    which = inputs.controller

    def branch(members):
        law = model.controllers[members[0]]

        def pick(trees):
            """The trial's own among the members' (same structures): data, not a branch."""
            if len(members) == 1:
                return trees[0]
            at = jnp.asarray(_positions(members, len(model.controllers)))[which]
            return jax.tree.map(lambda *leaves: jnp.stack(leaves)[at], *trees)

        def run(sensed, states):
            own = pick([states[m] for m in members])
            dx, new = law.update(sensed, own, pick([model.controller_params[m] for m in members]))
            # The state keeps the dtypes `init` gave it, the displacement the trial's.
            new = jax.tree.map(lambda a, b: jnp.asarray(a, b.dtype), new, own)
            states = list(states)
            for m in members:  # the trial's own controller's state is the new one
                mine = lambda a, b, m=m: jnp.where(which == m, a, b)  # noqa: E731
                states[m] = new if len(members) == 1 else jax.tree.map(mine, new, states[m])
            concave = laws.concave_of(law, new, k)
            return jnp.asarray(dx, sensed.x.dtype), tuple(states), concave

        return run

    group = np.zeros(len(model.controllers), np.int32)
    for g, members in enumerate(groups):
        group[list(members)] = g
    branches = [branch(members) for members in groups]
    return jax.lax.switch(jnp.asarray(group)[which], branches, sensed, s.law)


def _shared_laws(model: Model, states: tuple) -> list[tuple[int, ...]]:
    """The model's controllers grouped into laws: the same functions, and parameters and
    states of the same structures, shapes and dtypes (so one can stand for another)."""

    def layout(tree):
        leaves, treedef = jax.tree.flatten(tree)
        return treedef, tuple((jnp.shape(a), jnp.result_type(a)) for a in leaves)

    groups: dict = {}
    for i, c in enumerate(model.controllers):
        key = (c.update, c.concave, layout(model.controller_params[i]), layout(states[i]))
        groups.setdefault(key, []).append(i)
    return [tuple(members) for members in groups.values()]


def _positions(members, count: int) -> np.ndarray:
    """Each controller's position among `members` (0 for the others), indexed by controller."""
    at = np.zeros(count, np.int32)
    at[list(members)] = np.arange(len(members))
    return at


def fresh(model: Model, params: ControllerParams, inputs: TrialInputs) -> Trial:
    """The trial before its first touch: the open hand, nothing touched or sensed yet,
    running at stage OPEN. Its first two `step`s check the open hand and close it to the
    first touch (geometric sensing)."""
    at = probe.opening(model.objects.v0.dtype)
    k = at.x.shape[0]
    none = probe.Touch(
        ok=jnp.zeros(k, bool), at=at, path=jnp.zeros(k, at.x.dtype), reach_failed=jnp.zeros(k, bool)
    )
    s = _started(model, params, sensing.noise_key(inputs.seed), none, at.n, jnp.asarray(False))
    return s._replace(
        fingers=machine.init(k, at.x.dtype),
        outcome=jnp.int32(Outcome.RUNNING),
        stage=jnp.int32(probe.OPEN),
    )


def init(model: Model, params: ControllerParams, inputs: TrialInputs) -> Trial:
    """The trial after the first touch, every controller's fingers in their `init` state:
    `fresh`, then its steps OPEN and CLOSE (physics sensing: `physics.first_touch`)."""
    if model.sensing == "physics":
        key, sub = jax.random.split(sensing.noise_key(inputs.seed))
        touch, clear = physics.first_touch(model, params, _pose(inputs), sub)
        return _started(model, params, key, touch, touch.at.n, clear)
    s = fresh(model, params, inputs)
    return step(model, params, inputs, step(model, params, inputs, s))


def _started(model: Model, params: ControllerParams, key, touch: probe.Touch, n, clear) -> Trial:
    """The trial after its first touch `touch`, sensed normals n (k, 3), the open hand
    clear or not; `key` the sensing noise's from here on."""
    x = touch.at.x
    k = x.shape[0]
    fingers = machine.init(k, x.dtype)
    started = clear & jnp.all(touch.ok)
    done = started & _grasped(fingers, x, n, params)
    outcome = jnp.where(
        started, jnp.where(done, Outcome.DONE, Outcome.RUNNING), Outcome.UNREACHABLE
    )
    fingers = machine.finish(fingers, done, ~started)
    return Trial(
        at=touch.at._replace(n=n),
        fingers=fingers,
        law=tuple(
            laws.finger_states(law, p, k)
            for law, p in zip(model.controllers, model.controller_params, strict=True)
        ),
        x_prev=x,
        n_prev=n,
        t=_elapsed(touch, jnp.ones(k, bool), params),
        probes=jnp.int32(0),
        recoveries=jnp.int32(0),
        outcome=outcome.astype(jnp.int32),
        key=key,
        history=jnp.broadcast_to(x, (HISTORY,) + x.shape),
        stage=jnp.int32(probe.SEARCH),
        clear=clear,
    )


def step(model: Model, params: ControllerParams, inputs: TrialInputs, s: Trial) -> Trial:
    """One control step: the controller, one probe per active finger, the state machine;
    or, for a trial at stage OPEN or CLOSE (`fresh`), the check of its open hand or its
    first touch. Every stage goes through the same touch (`probe.touch`: one cast, one
    IK, one link check), so a program stepping trials at every stage holds them once.

    The controller reads the contacts where they are, as the loop carries them: the
    displacement's arithmetic then sits beside the probe's in one program, as it did
    before controllers were data, and the built-ins' floats stay the same bits.
    A trial that runs out of time ends TIMEOUT_CYCLING here; `result` tells a settled one
    (TIMEOUT_EQUILIBRIUM) from its contact history.
    """
    command = _command(model, params, inputs, s)
    pose = _pose(inputs)
    if model.sensing == "physics":
        touch = physics.probe(
            model, params, pose, s.at, command.dx, command.move, command.probe_key
        )
        return _advance(params, s, command, touch, touch.at.n)
    touch, clear = probe.touch(model, params, pose, s.at, command.dx, command.move, s.stage)
    # The first touch's noise is drawn as a probe's: `command` split the trial's key.
    sensed = sensing.sense(command.probe_key, touch.at.n, params)
    opened = s._replace(stage=jnp.int32(probe.CLOSE), clear=clear)
    closed = _started(model, params, command.key, touch, sensed, s.clear)
    searched = _advance(params, s, command, touch, sensed)
    return _pick(s.stage == probe.OPEN, opened, _pick(s.stage == probe.CLOSE, closed, searched))


class _Command(NamedTuple):
    """What a control step asks of its probe."""

    dx: jnp.ndarray  # (k, 3) each finger's displacement, m
    move: jnp.ndarray  # (k,) bool the fingers that probe
    states: tuple  # every controller's state after the law
    key: jnp.ndarray  # PRNG key the trial carries on
    probe_key: jnp.ndarray  # PRNG key of this probe's sensing noise


def _command(model: Model, params: ControllerParams, inputs: TrialInputs, s: Trial) -> _Command:
    """The controller's probe for the fingers of s."""
    plan, states, _ = control(model, params, inputs, s)
    key, sub = jax.random.split(s.key)
    return _Command(machine.command(s.fingers, plan), machine.active(s.fingers), states, key, sub)


def _advance(params: ControllerParams, s: Trial, command: _Command, touch, sensed) -> Trial:
    """The trial after the probe `command` asked for gave `touch` and sensed normals
    (k, 3): the state machine, the clock and the outcome."""
    x, n = s.at.x, s.at.n
    dx, move = command.dx, command.move
    n_new = jnp.where(touch.ok[:, None], sensed, n)
    fingers = machine.transition(s.fingers, machine.Event(touch.ok, dx), params)
    t = s.t + _elapsed(touch, move, params)
    done = _grasped(fingers, touch.at.x, n_new, params)
    lost = jnp.any(fingers.phase == Phase.LOST)
    timed_out = t >= params.t_max
    fingers = machine.finish(fingers, done, timed_out)
    ends = (Outcome.DONE, Outcome.LOST_CONTACT, Outcome.TIMEOUT_CYCLING)
    outcome = jnp.select([done, lost, timed_out], ends, Outcome.RUNNING)
    new = Trial(
        at=touch.at._replace(n=n_new),
        fingers=fingers,
        law=command.states,
        x_prev=x,
        n_prev=n,
        t=t,
        probes=s.probes + 1,
        recoveries=s.recoveries + jnp.sum(move & ~touch.ok).astype(jnp.int32),
        outcome=outcome.astype(jnp.int32),
        key=command.key,
        history=s.history.at[s.probes % HISTORY].set(touch.at.x),
        stage=s.stage,
        clear=s.clear,
    )
    # A state that went non-finite is kept as it was before, marked, and never a success.
    return jax.lax.cond(
        _finite(new.at, new.t),
        lambda: new,
        lambda: s._replace(outcome=jnp.int32(Outcome.NONFINITE)),
    )


def running(s: Trial) -> jnp.ndarray:
    """Whether the trial has not ended."""
    return s.outcome == Outcome.RUNNING


def spread(history):
    """How far the contacts strayed from their mean position: max over probes and fingers
    of |x − mean x| for a history (P, k, 3) of contacts, m. NumPy or JAX arrays."""
    return jnp.max(jnp.linalg.norm(history - jnp.mean(history, axis=0), axis=-1))


def settled(spread_steps):
    """Whether a search that timed out had settled (`SETTLED_STEPS`)."""
    return spread_steps <= SETTLED_STEPS


def result(inputs: TrialInputs, s: Trial) -> Result:
    """What the trial reports; a timeout whose contacts settled is TIMEOUT_EQUILIBRIUM."""
    f_n, m_n = controller.net_wrench(s.at.x, s.at.n)
    spread_steps = spread(s.history) / inputs.step_size
    equilibrium = (s.outcome == Outcome.TIMEOUT_CYCLING) & settled(spread_steps)
    outcome = jnp.where(equilibrium, Outcome.TIMEOUT_EQUILIBRIUM, s.outcome)
    return Result(
        outcome=outcome.astype(jnp.int32),
        time_s=s.t,
        n_probes=s.probes,
        recoveries=s.recoveries,
        force_residual=jnp.linalg.norm(f_n),
        moment_residual=jnp.linalg.norm(m_n),
        spread_steps=spread_steps,
        x=s.at.x,
        n=s.at.n,
    )


def finish(model: Model, params: ControllerParams, inputs: TrialInputs, s: Trial) -> Result:
    """`result`, and in physics sensing whether a done grasp holds the object (`held`)."""
    res = result(inputs, s)
    if model.sensing != "physics":
        return res
    held = physics.hold(model, params, _pose(inputs), s.at)
    return res._replace(held=held & (res.outcome == Outcome.DONE))


def simulate(model: Model, params: ControllerParams, inputs: TrialInputs) -> Result:
    """One whole trial, from the open hand to its outcome."""
    if model.sensing == "physics":  # written over a batch (`_batch_physics`): a batch of one
        one = _batch_physics(model, params, jax.tree.map(lambda x: x[None], inputs))
        return jax.tree.map(lambda x: x[0], one)
    s = fresh(model, params, inputs)  # its first steps: the open hand, the first touch
    s = jax.lax.while_loop(running, lambda s: step(model, params, inputs, s), s)
    return finish(model, params, inputs, s)


FIRST, PROBE, SETTLE, PUSH = 0, 1, 2, 3
"""A physics trial's stages (`_turn`): the first touch, a probe, the hold's
squeeze, then its releases PUSH … PUSH + physics.PUSHES − 1 (the first unpushed, the
reference of the pushes that follow: `physics.hold`); END after the last."""
END = PUSH + physics.PUSHES


class _Physics(NamedTuple):
    """A physics trial between two motions."""

    s: Trial
    stage: jnp.ndarray  # () int32 the next motion's stage (FIRST … END)
    squeezed: mjx.Data  # the hold's squeeze, the object let go (after SETTLE)
    held: jnp.ndarray  # () bool no push has moved the object past the tolerance yet
    rest: jnp.ndarray  # (3,) m where the object came to rest released unpushed (PUSH's)


class _Fixed(NamedTuple):
    """What a physics trial's motions share: its pose, its first touch's noise keys, the
    open hand and whether that hand's links are clear of the object."""

    pose: Pose
    key: jnp.ndarray  # the trial's state's key (`_started`)
    first_key: jnp.ndarray  # the first touch's sensor noise
    opening: Contact
    clear: jnp.ndarray  # () bool


def _physics_start(model: Model, params: ControllerParams, inputs: TrialInputs):
    """A physics trial before its first touch, (`_Fixed`, `_Physics`): the trial a
    placeholder of the shapes and dtypes a touch gives (contacts in the promotion of the
    open hand's and MJX's, MJX's time)."""
    phys = model.physics
    pose = _pose(inputs)
    key, first_key = jax.random.split(sensing.noise_key(inputs.seed))
    opening = physics.opening(phys)
    fixed = _Fixed(pose, key, first_key, opening, physics.open_clear(model, params, pose))
    k = opening.x.shape[0]
    blank = physics.blank(phys)
    real = jnp.result_type(opening.x, blank.site_xpos)
    none = probe.Touch(
        ok=jnp.zeros(k, bool),
        at=opening._replace(x=opening.x.astype(real), n=opening.n.astype(real)),
        path=jnp.zeros(k, real),
        reach_failed=jnp.zeros(k, bool),
        time=jnp.int32(0) * phys.model.opt.timestep,
    )
    c = _Physics(
        s=_started(model, params, key, none, none.at.n, fixed.clear),
        stage=jnp.int32(FIRST),
        squeezed=blank,
        held=jnp.asarray(True),
        rest=jnp.zeros(3, blank.xpos.dtype),
    )
    return fixed, c


def _pick(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _turn(model: Model, params: ControllerParams, inputs: TrialInputs, fixed: _Fixed, c: _Physics):
    """One motion of a physics trial, the stage's (`init`'s first touch, `step`'s probe,
    the hold's squeeze or a push), and its outcome applied. Every stage's plan is
    computed (IK and the law, cheap beside a motion's steps) and the stage's is run, so
    MJX's step (a collision function per object piece, most of the program) has one
    call site (`physics.run`)."""
    phys = model.physics
    pose = fixed.pose
    s, stage = c.s, c.stage
    first, probing = stage == FIRST, stage == PROBE
    command = _command(model, params, inputs, s)
    at = _pick(first, fixed.opening, s.at)
    move = jnp.where(first, True, command.move)
    d = physics.rest(phys, pose, at.q)
    settle = physics.settle_plan(phys, params, d, s.at)
    plans = [
        physics.first_plan(phys),
        physics.probe_plan(phys, params, d, at, command.dx, move),
        settle,
        physics.push_plan(settle),
    ]
    plan = jax.tree.map(lambda *p: jnp.stack(p)[jnp.minimum(stage, PUSH)], *plans)
    pushing = stage >= PUSH
    start = _pick(
        pushing,
        physics.pushed(phys, c.squeezed, physics.push(jnp.maximum(stage - PUSH, 0))),
        d.replace(ctrl=plan.hold),
    )
    motion = physics.run(phys, params, start, plan)
    noise = jnp.where(first, fixed.first_key, command.probe_key)
    touch = physics.touch(model, params, pose, at, motion, move, noise)
    after = _pick(
        first,
        _started(model, params, fixed.key, touch, touch.at.n, fixed.clear),
        _advance(params, s, command, touch, touch.at.n),
    )
    s = _pick(first | probing, after, s)
    end = physics.centre(phys, motion.d)
    rest = jnp.where(stage == PUSH, end, c.rest)
    held = c.held & ~((stage > PUSH) & physics.slipped(end, rest))
    searched = jnp.where(running(s), PROBE, jnp.where(s.outcome == Outcome.DONE, SETTLE, END))
    stage = jnp.select([first | probing, stage == SETTLE, held], [searched, PUSH, stage + 1], END)
    squeezed = _pick(pushing, c.squeezed, physics.released(phys, motion.d, start))
    return _Physics(s=s, stage=stage.astype(jnp.int32), squeezed=squeezed, held=held, rest=rest)


def _batch_physics(model: Model, params: ControllerParams, inputs: TrialInputs) -> Result:
    """`init`, `step` until the end and `finish` of a batch of physics trials (leading
    axis of `inputs`), as one loop of motions (`_turn`) over the batch until every
    trial has reached END; a trial that has keeps its state.

    This is what `vmap` of the loop of one trial computes, written over the batch: vmap
    batches a while loop's body once to find which carries the lanes share, then again
    for the program, and each pass walks MJX's step (half the physics program's trace,
    `bench/physics_compile.py`)."""
    fixed, c = jax.vmap(_physics_start, in_axes=(None, None, 0))(model, params, inputs)
    lanes = jax.vmap(_turn, in_axes=(None, None, 0, 0, 0))

    def turn(c: _Physics) -> _Physics:
        return jax.vmap(_pick)(c.stage < END, lanes(model, params, inputs, fixed, c), c)

    c = jax.lax.while_loop(lambda c: jnp.any(c.stage < END), turn, c)
    res = jax.vmap(result)(inputs, c.s)
    return res._replace(held=c.held & (res.outcome == Outcome.DONE))


def batch(model: Model, params: ControllerParams, inputs: TrialInputs) -> Result:
    """`simulate` over a batch of trials (leading axis of `inputs`), on at least `WIDTH`
    lanes (`at_width`)."""
    if model.sensing == "physics":
        return at_width(lambda i: _batch_physics(model, params, i), inputs)
    return at_width(jax.vmap(lambda i: simulate(model, params, i)), inputs)


def at_width(run, inputs: TrialInputs):
    """`run(inputs)` (a function over a batch: its leading axis), a batch of fewer than
    `WIDTH` trials padded with copies of its first, and the copies' results dropped."""
    n = jax.tree.leaves(inputs)[0].shape[0]
    if n >= WIDTH:
        return run(inputs)
    fill = lambda a: jnp.concatenate([a, jnp.repeat(a[:1], WIDTH - n, axis=0)])  # noqa: E731
    return jax.tree.map(lambda a: a[:n], run(jax.tree.map(fill, inputs)))


class Record(NamedTuple):
    """Per-probe record of one trial for replay (P probes; frozen after the end)."""

    x: jnp.ndarray  # (P, k, 3)
    n: jnp.ndarray  # (P, k, 3)
    phase: jnp.ndarray  # (P, k) int32 `record_phase`
    force_residual: jnp.ndarray  # (P,)
    moment_residual: jnp.ndarray  # (P,)
    t: jnp.ndarray  # (P,)
    outcome: jnp.ndarray  # (P,) int32 `Outcome` (RUNNING until the end)


def trace(model: Model, params: ControllerParams, inputs: TrialInputs, probes: int):
    """A trial with its whole per-probe record: (Result, Record), record index 0 = first touch.

    `probes` must be at least `max_probes(params)` for the trial to finish inside the
    record; a trial still running at the end has outcome RUNNING.
    """

    def snap(s: Trial):
        f_n, m_n = (jnp.linalg.norm(v) for v in controller.net_wrench(s.at.x, s.at.n))
        return s.at.x, s.at.n, record_phase(model, params, inputs, s), f_n, m_n, s.t, s.outcome

    def advance(s):
        return step(model, params, inputs, s)

    if model.sensing == "physics":
        s, rec = _recorded(snap, advance, init(model, params, inputs), probes)
    else:  # from `fresh`, one step site: the record from the second step (the first touch) on
        s, rec = _recorded(snap, advance, fresh(model, params, inputs), probes + 2)
        rec = [a[2:] for a in rec]
    return finish(model, params, inputs, s), Record(*rec)


def _trace_in_batch(model: Model, params: ControllerParams, inputs: TrialInputs, probes: int):
    """`trace` of one trial as a batch of one (`at_width`), so that it rounds as the trial
    did in its run's batch."""
    one = jax.tree.map(lambda a: a[None], inputs)
    out = at_width(jax.vmap(lambda i: trace(model, params, i, probes)), one)
    return jax.tree.map(lambda a: a[0], out)


traced = jax.jit(_trace_in_batch, static_argnames="probes")
"""`trace` as its run's batch ran it (`WIDTH`), jitted once for the process: each record
length and model's shapes compile once, whoever replays (a run's pictures and records,
`hgjax show`, `simulate_trial`)."""


def _recorded(snap, advance, s0: Trial, steps: int):
    """(final state, record): `snap` of s0 and of the state after each of up to `steps`
    steps, `steps + 1` entries. A `while_loop` that stops at the trial's end (a scan would
    run all `steps`, most of a replay's time on a GPU), the entries after it the last
    one, frozen, as a state that no longer steps would snap."""
    first = snap(s0)
    rec = jax.tree.map(lambda a: jnp.zeros((steps + 1,) + a.shape, a.dtype).at[0].set(a), first)

    def more(c):
        k, s, _ = c
        return (k < steps) & running(s)

    def body(c):
        k, s, rec = c
        s = advance(s)
        return k + 1, s, jax.tree.map(lambda r, a: r.at[k + 1].set(a), rec, snap(s))

    k, s, rec = jax.lax.while_loop(more, body, (jnp.int32(0), s0, rec))
    after = jnp.arange(steps + 1) > k

    def frozen(r):
        return jnp.where(after.reshape((-1,) + (1,) * (r.ndim - 1)), r[k], r)

    return s, [frozen(r) for r in rec]


def record_phase(model: Model, params: ControllerParams, inputs: TrialInputs, s: Trial):
    """The phase a record shows for each finger (k,) int32: the machine's, CONCAVE for a
    finger in contact whose controller says it is on its concave law (`laws.Controller.
    concave`), as the controller would answer at the next step: the law a finger holds
    after the probe, whose displacement the next probe makes. Controllers are pure, so
    asking twice changes nothing."""
    _, _, concave = control(model, params, inputs, s)
    concave = machine.in_contact(s.fingers) & concave
    return jnp.where(concave, Phase.CONCAVE, s.fingers.phase).astype(jnp.int32)


def max_probes(params: ControllerParams) -> int:
    """An upper bound on the probes of any trial: each costs at least one dwell."""
    return int(params.t_max / params.dwell) + 1
