"""Physics sensing: each probe is real MJX dynamics, each touch read from a load cell.

The hand of `scenes.physics` has a position servo on every hinge and a 6-axis
force/torque sensor in each spherical fingertip. A probe is motion: IK of the fingertip
sphere's centre (`kinematics.ik`) gives joint setpoints at the ends of its segments —
retract along the normal by the clearance, translate by Δx, approach along the old −n up
to `approach_max` — and the setpoints move between them at `params.speed`. Translation
and approach are a guarded move: a finger stops the moment its load cell reads more than
`TOUCH_FORCE`, and from there its servo presses along the force with `PRESS_FORCE`
(the unit force of the law) and settles for `SETTLE_STEPS`. The contact point and normal
are then those of the load cell's wrench (`contact_from_wrench`), never MJX's contact
list. The object is held in place during the search (its free joint reset every step);
`hold` lets it go.

Time is the simulation's: steps × timestep. A probe whose approach meets nothing, or
whose links would pass through the object (the geometric trial's test on the true mesh,
`links_clear`), fails, and the finger is put back on its old contact for the next
probe (that return is not simulated). The geometric probe's wrap round an edge after a
missed approach is not done here: such a probe fails and the state machine recovers.

Every motion — the first touch, a probe, the hold's squeeze and each push — is a `Plan`
(its setpoint schedule, guard and length as data) that `run` steps: the only `mjx.step`
of the trial, so a program compiles MJX's step (a collision function per object piece)
once, however many motions it makes (`rollout._batch_physics` runs whole trials as
one loop of plans; `first_touch`, `probe` and `hold` run one plan each).

Every function is for one trial and takes the model first; `model.physics` is the
`Physics` of `make_physics`, one object per physics model (`pose.obj` is not read).
"""

from __future__ import annotations

import contextlib
import functools
import io
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import mujoco

if TYPE_CHECKING:
    from mujoco import mjx

from hgjax.trial import kinematics
from hgjax.trial.kinematics import PITCH_WEIGHT, Hand
from hgjax.trial.params import ControllerParams
from hgjax.trial.probe import TINY, Contact, Pose, Touch, links_clear
from scenes import physics as scene
from scenes.scene import APPROACH_STAGES, DOFS_PER_FINGER, hand_info, open_pose

TOUCH_FORCE = 0.05
"""N. A guarded move stops when its load cell reads more than this: a twentieth of the
press, well above the sensor's reading in free motion (the tip's own inertia, ~1e-4 N)."""
PRESS_FORCE = 1.0
"""N. The unit force of the law, as the servo's static push along the sensed normal
(Jᵀ F / KP of setpoint); the contact's own give leaves 0.92 N of it (`scenes.physics.
CONTACT_TIME`)."""
SETTLE_STEPS = 40
"""Steps a finger presses before its wrench is read (0.16 s). From rest on the surface
the press is within 1e-3 of its final force in 21 steps (`bench/physics_servo.py`); a
guarded move arrives moving, so twice that."""
HOLD_FORCE = 0.5
"""N on the released object, along each of ±x, ±y, ±z in turn, for the hold test: half
the unit squeeze, so friction (μ = 1) between two fingers could bear it four times, and
their torsion (`scenes.physics.CONDIM`) its moment about the contacts' line when that
line misses the object's centre by a few millimetres."""
HOLD_STEPS = 100
"""Steps the disturbance acts (0.4 s): a free object under it would move 0.3 m."""
TINY2 = 1e-30
"""Below this (N² m²) a wrench is no wrench."""

HOLD_TOLERANCE = 0.003
"""m. The grasp holds if every push moves the object's centre less than this from where
it comes to rest unpushed (`hold`)."""


@functools.cache
def _mjx():
    """MuJoCo MJX, imported at its first use: a run of geometric sensing never needs it,
    and its import is a third of a second of every run's start."""
    with contextlib.redirect_stdout(io.StringIO()):  # MJX prints a line per missing backend
        from mujoco import mjx
    return mjx


def blank(phys: Physics) -> mjx.Data:
    """MJX's data of the model before any step (`mjx.make_data`)."""
    return _mjx().make_data(phys.model)


class Physics(NamedTuple):
    """The MJX model of `scenes.physics.physics_model` and what a trial reads of it."""

    model: mjx.Model
    hand: Hand  # the kinematic hand whose tip sites are the sphere centres (IK)
    centre_site: jnp.ndarray  # (k,) int32 load-cell sites in `model`
    hand_joint: jnp.ndarray  # (k, n) int32 each finger's hinges in `model`, dof order
    force_adr: jnp.ndarray  # (k,) int32 sensordata address of each force sensor
    torque_adr: jnp.ndarray  # (k,) int32 sensordata address of each torque sensor
    object_body: jnp.ndarray  # () int32
    object_qpos: jnp.ndarray  # () int32 first qpos of the object's free joint
    object_dof: jnp.ndarray  # () int32 first dof of the object's free joint


def make_physics(mj_model: mujoco.MjModel) -> Physics:
    """The `Physics` of a model built by `scenes.physics.physics_model`."""
    name = lambda t, n: mujoco.mj_name2id(mj_model, t, n)  # noqa: E731
    hand_m = scene.centre_hand_model()
    centres = [name(mujoco.mjtObj.mjOBJ_SITE, s) for s in scene.CENTRE_SITES]
    hand = kinematics.make_hand(
        hand_m, [mujoco.mj_name2id(hand_m, mujoco.mjtObj.mjOBJ_SITE, s) for s in scene.CENTRE_SITES]
    )
    hinges = [
        [mujoco.mj_id2name(hand_m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in f]
        for f in hand_info(hand_m).joint
    ]
    joint = name(mujoco.mjtObj.mjOBJ_JOINT, scene.OBJECT_BODY)
    adr = lambda names: jnp.asarray(  # noqa: E731
        [mj_model.sensor_adr[name(mujoco.mjtObj.mjOBJ_SENSOR, s)] for s in names], jnp.int32
    )
    return Physics(
        model=_mjx().put_model(mj_model),
        hand=hand,
        centre_site=jnp.asarray(centres, jnp.int32),
        hand_joint=jnp.asarray(
            [[name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in f] for f in hinges], jnp.int32
        ),
        force_adr=adr(scene.FORCE_SENSORS),
        torque_adr=adr(scene.TORQUE_SENSORS),
        object_body=jnp.int32(name(mujoco.mjtObj.mjOBJ_BODY, scene.OBJECT_BODY)),
        object_qpos=jnp.int32(mj_model.jnt_qposadr[joint]),
        object_dof=jnp.int32(mj_model.jnt_dofadr[joint]),
    )


# --------------------------------------------------------------------------- sensing


def contact_from_wrench(force, torque, centre, radius):
    """The contact on a spherical fingertip from the wrench it bears (Bicchi et al. 1993).

    A soft-finger contact at p on the sphere |p − c| = r, with the object's outward
    normal n there (p = c − r n), passes a force F and a moment τ n about n; about the
    centre the wrench is (F, m) with m = −r n × F + τ n. Writing n = α F̂ + w (w ⊥ F̂),
    the part of m across F̂ is (τ − r|F| J) w with J w = w × F̂, a rotation by 90°
    there, and m·F̂ = τ α; with |n| = 1 these give τ² as the positive root of
    s² + (r²|F|² − |m|²) s − (m·F̂)² r²|F|² = 0, then w, then α > 0 (the line of action
    enters the sphere where the force pushes in). Without torsion this is the point
    where the line of action of F meets the sphere.

    Args:
      force: (..., 3) force on the fingertip from the object, N (world frame).
      torque: (..., 3) its moment about the centre, N m.
      centre: (..., 3) the sphere's centre, m.
      radius: the sphere's radius, m.

    Returns:
      x: (..., 3) the contact point, m; n: (..., 3) the object's outward unit normal
      there; torsion: (...,) the moment about n, N m. A wrench whose line of action
      misses the sphere gives the point nearest to it.
    """
    f = jnp.linalg.norm(force, axis=-1, keepdims=True)
    f_hat = force / jnp.maximum(f, TINY)
    along = jnp.sum(torque * f_hat, axis=-1, keepdims=True)
    across = torque - along * f_hat
    big_r2 = (radius * f) ** 2
    m2 = jnp.sum(torque**2, axis=-1, keepdims=True)
    b, c = big_r2 - m2, (along * radius * f) ** 2
    root = jnp.sqrt(b**2 + 4 * c)
    # The positive root, in the form without cancellation for either sign of b.
    s = jnp.where(b > 0, 2 * c / jnp.maximum(b + root, TINY2), 0.5 * (root - b))
    tau = jnp.sign(along) * jnp.sqrt(s)
    w = (tau * across + radius * f * jnp.cross(across, f_hat)) / jnp.maximum(s + big_r2, TINY2)
    alpha = jnp.sqrt(jnp.maximum(1.0 - jnp.sum(w**2, axis=-1, keepdims=True), 0.0))
    n = alpha * f_hat + w
    n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), TINY)
    return centre - radius * n, n, tau[..., 0]


def _load(phys: Physics, d: mjx.Data):
    """Force on each fingertip from the object and its moment about the centre, world
    frame (k, 3) each: the load cell reads the wrench the distal link passes to the tip,
    in the site's frame, which balances the contact's."""
    rot = d.site_xmat[phys.centre_site]  # (k, 3, 3) site-to-world
    read = lambda adr: d.sensordata[adr[:, None] + jnp.arange(3)]  # noqa: E731
    return -jnp.einsum("kij,kj->ki", rot, read(phys.force_adr)), -jnp.einsum(
        "kij,kj->ki", rot, read(phys.torque_adr)
    )


def _sensed(phys: Physics, params: ControllerParams, d: mjx.Data, key):
    """The contact each load cell reads (x, n (k, 3)), with the sensor noise of
    `params.force_noise` and `params.torque_noise` (`params.noise_rad` is geometric
    sensing's)."""
    force, torque = _load(phys, d)
    kf, kt = jax.random.split(key)
    force = force + params.force_noise * jax.random.normal(kf, force.shape, force.dtype)
    torque = torque + params.torque_noise * jax.random.normal(kt, torque.shape, torque.dtype)
    x, n, _ = contact_from_wrench(force, torque, d.site_xpos[phys.centre_site], scene.TIP_RADIUS)
    return x, n


# --------------------------------------------------------------------------- motion


def _mat_to_quat(r):
    """Unit quaternion (4,) wxyz of a rotation matrix (3, 3): Shepperd's method, the
    largest of the four squared components picked without a branch."""
    t = jnp.trace(r)
    cands = jnp.stack(
        [
            jnp.array([1 + t, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
            jnp.array(
                [r[2, 1] - r[1, 2], 1 + 2 * r[0, 0] - t, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]
            ),
            jnp.array(
                [r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 + 2 * r[1, 1] - t, r[1, 2] + r[2, 1]]
            ),
            jnp.array(
                [r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 + 2 * r[2, 2] - t]
            ),
        ]
    )
    q = cands[jnp.argmax(jnp.array([t, r[0, 0], r[1, 1], r[2, 2]]))]
    q = q / jnp.linalg.norm(q)
    return q * jnp.where(q[0] < 0, -1.0, 1.0)


def rest(phys: Physics, pose: Pose, q) -> mjx.Data:
    """Data at rest, its kinematics done: the hand at q (nq,) with its servos' setpoints
    there, the object at its pose."""
    m = phys.model
    d = blank(phys)
    obj = jnp.concatenate([pose.pos, _mat_to_quat(pose.rot)]).astype(d.qpos.dtype)
    qpos = jax.lax.dynamic_update_slice(d.qpos.at[: q.shape[0]].set(q), obj, (phys.object_qpos,))
    return _mjx().kinematics(m, d.replace(qpos=qpos, ctrl=q.astype(d.ctrl.dtype)))


def _in_place(phys: Physics, d: mjx.Data, held: mjx.Data, free=False) -> mjx.Data:
    """d with the object put back where `held` has it, at rest; d as it is if `free`."""
    obj = jax.lax.dynamic_slice(held.qpos, (phys.object_qpos,), (7,))
    obj = jnp.where(free, jax.lax.dynamic_slice(d.qpos, (phys.object_qpos,), (7,)), obj)
    vel = jnp.where(free, jax.lax.dynamic_slice(d.qvel, (phys.object_dof,), (6,)), 0.0)
    return d.replace(
        qpos=jax.lax.dynamic_update_slice(d.qpos, obj, (phys.object_qpos,)),
        qvel=jax.lax.dynamic_update_slice(d.qvel, vel.astype(d.qvel.dtype), (phys.object_dof,)),
    )


def step(phys: Physics, d: mjx.Data, held: mjx.Data) -> mjx.Data:
    """One `mjx.step` of d with the object first put back where `held` has it, at rest:
    how the search holds the object in place."""
    return _mjx().step(phys.model, _in_place(phys, d, held))


def _press(phys: Physics, d: mjx.Data, direction, force):
    """Joint setpoints (nq,) that push each fingertip along `direction` (k, 3) with
    `force` (N) from where it is in d: the servo's static torque Jᵀ F at the tip's
    centre, so q_set = q + Jᵀ F / KP (a normal force passes through the centre)."""
    q = d.qpos[: phys.hand.lower.shape[0]]
    centre = d.site_xpos[phys.centre_site]
    joint = phys.hand_joint
    offsets = [
        kinematics.hinge_jacobian(d.xaxis[joint[i]], d.xanchor[joint[i]], centre[i]).T
        @ (force * direction[i])
        for i in range(centre.shape[0])
    ]
    return q + jnp.concatenate(offsets) / scene.KP


class Plan(NamedTuple):
    """A motion as data: the setpoint schedule `run` follows and when it ends. Every
    motion of a trial (the first touch, a probe, the hold's settle and pushes) is one
    `Plan`, so that one `run`, the trial's only `mjx.step`, steps them all."""

    hold: jnp.ndarray  # (nq,) setpoints of the fingers not moving (and the start's)
    waypoints: jnp.ndarray  # (W, nq) joint setpoints at the segments' ends
    lengths: jnp.ndarray  # (W,) m, each segment's fingertip path (its time at `speed`)
    segments: jnp.ndarray  # () int32 the real segments: those past are padding
    guard_from: jnp.ndarray  # () int32 the first segment whose touch stops a finger
    move: jnp.ndarray  # (k,) bool the fingers that follow the waypoints
    steps: jnp.ndarray  # () int32 the fewest steps the motion takes
    free: jnp.ndarray  # () bool the object is let go (else held where the start has it)


class _Motion(NamedTuple):
    """Where a motion left the hand."""

    d: mjx.Data  # the last step's data
    touched: jnp.ndarray  # (k,) bool: the guard tripped
    path: jnp.ndarray  # (k,) m travelled by each fingertip centre
    steps: jnp.ndarray  # () int32 physics steps taken


SEGMENTS = max(APPROACH_STAGES, 3)
"""Waypoints of every plan: the first touch's stages, or a probe's three segments
(retract, translate, approach) padded."""


def _plan(hold, waypoints, lengths, guard_from, move, steps=0, free=False) -> Plan:
    """A `Plan` of these segments, padded to `SEGMENTS` with the last waypoint."""
    w = waypoints.shape[0]
    pad = SEGMENTS - w
    return Plan(
        hold=hold,
        waypoints=jnp.concatenate([waypoints, jnp.repeat(waypoints[-1:], pad, axis=0)]),
        lengths=jnp.concatenate([lengths, jnp.zeros(pad, lengths.dtype)]),
        segments=jnp.int32(w),
        guard_from=jnp.int32(guard_from),
        move=move,
        steps=jnp.int32(steps),
        free=jnp.asarray(free),
    )


def run(phys: Physics, params: ControllerParams, d0: mjx.Data, plan: Plan) -> _Motion:
    """Servo the fingers from d0 (its ctrl `plan.hold`) as `plan` says.

    The setpoint of a finger in `plan.move` runs from `hold` through the waypoints in
    straight joint-space lines, segment j taking lengths[j] / speed seconds; the fingers
    not moving keep `hold`. From segment `guard_from` on, a moving finger whose load cell
    reads more than `TOUCH_FORCE` stops there and presses with `PRESS_FORCE` along what
    it reads; the motion ends when every touched finger has pressed `SETTLE_STEPS` steps,
    the rest have run their whole path, and `plan.steps` steps have passed. The object
    is held where d0 has it, unless `plan.free`.
    """
    dt = phys.model.opt.timestep
    real = jnp.arange(SEGMENTS) < plan.segments
    counts = jnp.maximum(jnp.ceil(plan.lengths / (params.speed * dt)), 1).astype(jnp.int32)
    counts = jnp.where(real, counts, 0)
    ends = jnp.cumsum(counts)
    starts = ends - counts
    guard_at = starts[plan.guard_from]
    points = jnp.concatenate([plan.hold[None], plan.waypoints])
    dofs = lambda v: jnp.repeat(v, DOFS_PER_FINGER)  # noqa: E731
    move = plan.move
    k = move.shape[0]

    def setpoint(i):
        j = jnp.clip(jnp.searchsorted(ends, i, side="right"), 0, plan.segments - 1)
        frac = jnp.clip((i - starts[j] + 1) / jnp.maximum(counts[j], 1), 0.0, 1.0)
        return points[j] + frac * (points[j + 1] - points[j])

    def body(c):
        d, i, touched, settled, press, path = c
        ctrl = jnp.where(dofs(move & ~touched), setpoint(i), press)
        before = d.site_xpos[phys.centre_site]
        d = _mjx().step(phys.model, _in_place(phys, d.replace(ctrl=ctrl), d0, plan.free))
        force, _ = _load(phys, d)
        magnitude = jnp.linalg.norm(force, axis=-1)
        new = move & ~touched & (i >= guard_at) & (magnitude > TOUCH_FORCE)
        # Press along the object's push on the tip, reversed: into the surface.
        aim = _press(phys, d, -force / jnp.maximum(magnitude, TINY)[:, None], PRESS_FORCE)
        press = jnp.where(dofs(new), aim, press)
        touched = touched | new
        path = path + jnp.linalg.norm(d.site_xpos[phys.centre_site] - before, axis=-1)
        return d, i + 1, touched, jnp.where(touched, settled + 1, 0), press, path

    def running(c):
        _, i, touched, settled, _, _ = c
        settling = jnp.any(touched & (settled < SETTLE_STEPS))
        return settling | (i < plan.steps) | ((i < ends[-1]) & jnp.any(move & ~touched))

    zero = jnp.zeros(k, jnp.int32)
    dtype = plan.hold.dtype
    carry = (d0, jnp.int32(0), jnp.zeros(k, bool), zero, plan.hold, jnp.zeros(k, dtype))
    d, steps, touched, _, _, path = jax.lax.while_loop(running, body, carry)
    return _Motion(d=d, touched=touched, path=path, steps=steps)


def touch(model, params, pose, at: Contact, motion: _Motion, move, key) -> Touch:
    """The Touch a motion gives: the sensed contacts of the fingers that touched with
    their links clear of the object; the old contact elsewhere."""
    phys = model.physics
    d = motion.d
    nq = phys.hand.lower.shape[0]
    x, n = _sensed(phys, params, d, key)
    pts = kinematics.link_points(phys.hand, d.qpos[:nq])
    clear = links_clear(model, params, pose, pts)
    ok = move & motion.touched & clear
    q = jnp.where(jnp.repeat(ok, DOFS_PER_FINGER), d.qpos[:nq].astype(at.q.dtype), at.q)
    return Touch(
        ok=ok,
        at=Contact(q=q, x=jnp.where(ok[:, None], x, at.x), n=jnp.where(ok[:, None], n, at.n)),
        path=jnp.where(move, motion.path, 0.0),
        reach_failed=move & motion.touched & ~clear,
        time=motion.steps * phys.model.opt.timestep,
    )


def _centres(phys: Physics, q):
    return kinematics.link_points(phys.hand, q)[:, -1]


def probe_plan(phys: Physics, params: ControllerParams, d: mjx.Data, at: Contact, dx, move):
    """The `Plan` of a probe of the fingers in `move` (k,) from their contacts `at` by
    dx (k, 3), m, with d the data at rest at `at.q` (`rest`): IK of the fingertip
    centres at the ends of the retract, the translation and the approach; the fingers
    press on their old contacts until they move."""
    q, x, n = at
    r = scene.TIP_RADIUS
    here = _centres(phys, q)
    up = x + (r + params.clearance) * n
    ends = [up, up + dx, up + dx - params.approach_max * n]
    waypoints, q_i = [], q
    for end in ends:
        q_i = kinematics.ik(phys.hand, q_i, jnp.where(move[:, None], end, here)).q
        waypoints.append(q_i)
    lengths = jnp.stack(
        [
            jnp.max(jnp.where(move, jnp.linalg.norm(v, axis=-1), 0.0))
            for v in (up - here, dx, params.approach_max * n)
        ]
    )
    hold = _press(phys, d, -n, PRESS_FORCE)
    return _plan(hold, jnp.stack(waypoints), lengths, 1, move)


def probe(model, params: ControllerParams, pose: Pose, at: Contact, dx, move, key=None) -> Touch:
    """Probe with the fingers in `move` (k,) from their contacts `at` by dx (k, 3), m:
    `hgjax.trial.probe.probe` in physics. `key`: the sensor noise's PRNG key."""
    phys = model.physics
    key = jax.random.key(0) if key is None else key
    d = rest(phys, pose, at.q)
    plan = probe_plan(phys, params, d, at, dx, move)
    motion = run(phys, params, d.replace(ctrl=plan.hold), plan)
    return touch(model, params, pose, at, motion, move, key)


def opening(phys: Physics) -> Contact:
    """The open hand as a contact: its joint angles and fingertip centres, no normal."""
    q0 = jnp.asarray(open_pose(), phys.hand.lower.dtype)
    start = _centres(phys, q0)
    return Contact(q=q0, x=start, n=jnp.zeros_like(start))


def first_plan(phys: Physics) -> Plan:
    """The `Plan` of the first touch: each fingertip's centre follows the straight line
    from the open hand toward the other finger, through `APPROACH_STAGES` IK waypoints
    with the distal link held along the line, a guarded move the whole way."""
    q0, start, _ = opening(phys)
    dtype = q0.dtype
    k = start.shape[0]
    end = start * jnp.array([0.0, 1.0, 1.0], dtype)  # the line's end: x = 0
    frac = jnp.arange(1, APPROACH_STAGES + 1, dtype=dtype) / APPROACH_STAGES
    pitch = jnp.full(k, jnp.pi / 2, dtype)

    def stage(q, target):
        q = kinematics.ik(phys.hand, q, target, pitch, PITCH_WEIGHT).q
        return q, q

    _, waypoints = jax.lax.scan(stage, q0, start + frac[:, None, None] * (end - start))
    lengths = jnp.full(
        APPROACH_STAGES, jnp.max(jnp.linalg.norm(end - start, axis=-1)) / APPROACH_STAGES
    )
    return _plan(q0, waypoints, lengths, 0, jnp.ones(k, bool))


def open_clear(model, params: ControllerParams, pose: Pose) -> jnp.ndarray:
    """Whether the open hand's links are clear of the object: () bool."""
    q0 = jnp.asarray(open_pose(), model.physics.hand.lower.dtype)
    return jnp.all(links_clear(model, params, pose, kinematics.link_points(model.hand, q0)))


def first_touch(model, params: ControllerParams, pose: Pose, key=None):
    """Close the open hand until each fingertip meets the object (`first_plan`):
    `probe.first_touch` in physics.

    Returns a `Touch` and whether the open hand's links are clear of the object.
    """
    phys = model.physics
    key = jax.random.key(0) if key is None else key
    plan = first_plan(phys)
    at = opening(phys)
    motion = run(phys, params, rest(phys, pose, at.q), plan)
    return touch(model, params, pose, at, motion, plan.move, key), open_clear(model, params, pose)


PUSHES = 7
"""The hold test's motions after its squeeze, the object let go in each: first with no
push (where the released object comes to rest under the squeeze alone, `push(0)`), then
pushed along +x, +y, +z, −x, −y, −z."""


def push(i) -> jnp.ndarray:
    """The hold test's i-th push on the object (3,), N: none for i = 0 (the baseline)."""
    return (jnp.concatenate([jnp.zeros((1, 3)), jnp.eye(3), -jnp.eye(3)]) * HOLD_FORCE)[i]


def settle_plan(phys: Physics, params: ControllerParams, d: mjx.Data, at: Contact) -> Plan:
    """The `Plan` of the hold's squeeze, with d the data at rest at `at.q`: the fingers
    press along their sensed normals with `params.hold_squeeze` for `SETTLE_STEPS`, the
    object held."""
    hold = _press(phys, d, -at.n, params.hold_squeeze)
    k = at.x.shape[0]
    return _plan(hold, hold[None], jnp.zeros(1, hold.dtype), 0, jnp.zeros(k, bool), SETTLE_STEPS)


def push_plan(settle: Plan) -> Plan:
    """The `Plan` of one of the hold's pushes after `settle`: the same squeeze, the
    object let go, `HOLD_STEPS` steps."""
    return settle._replace(steps=jnp.int32(HOLD_STEPS), free=jnp.asarray(True))


def released(phys: Physics, settled: mjx.Data, held: mjx.Data) -> mjx.Data:
    """The squeeze's last data with the object let go where `held` has it, at rest."""
    return _in_place(phys, settled, held)


def pushed(phys: Physics, d: mjx.Data, force) -> mjx.Data:
    """d with `force` (3,), N, acting on the object's centre."""
    wrench = jnp.zeros_like(d.xfrc_applied[0]).at[:3].set(force)
    return d.replace(xfrc_applied=d.xfrc_applied.at[phys.object_body].set(wrench))


def centre(phys: Physics, d: mjx.Data) -> jnp.ndarray:
    """The object's centre in d (3,), m."""
    return d.xpos[phys.object_body]


def slipped(end: jnp.ndarray, rest: jnp.ndarray) -> jnp.ndarray:
    """Whether a push that left the object's centre at `end` (..., 3) moved it
    `HOLD_TOLERANCE` or more from `rest`, where the unpushed release left it (`hold`)."""
    return jnp.linalg.norm(end - rest, axis=-1) >= HOLD_TOLERANCE


def hold(model, params: ControllerParams, pose: Pose, at: Contact) -> jnp.ndarray:
    """Whether the grasp at `at` holds the object: () bool.

    The fingers press along their sensed normals with `params.hold_squeeze` and settle
    with the object still held (`settle_plan`); then the object is let go, from that
    settled state each time, for `HOLD_STEPS`: once with no push, then pushed with
    `HOLD_FORCE` along ±x, ±y, ±z in turn (`push`). It holds if under every push the
    object's centre ends less than `HOLD_TOLERANCE` from where it ends with none.

    The unpushed release is the reference because the servos do not squeeze equally:
    each finger's setpoint is its own press, so the two forces differ by a few percent
    and the released object moves until they balance (about 0.1 mm at 1 N, 0.5 mm at
    5 N, 4.7 mm at 15 N on the box of the tests) — the grasp settling, not slip.
    """
    _, ends = releases(model, params, pose, at)
    return ~jnp.any(slipped(ends[1:], ends[0]))


def releases(model, params: ControllerParams, pose: Pose, at: Contact):
    """The motions of `hold` at `at`: the squeeze's last data (the object held there),
    and where each release (`push(i)`, the first unpushed) leaves the object's centre
    (PUSHES, 3), m."""
    phys = model.physics
    d0 = rest(phys, pose, at.q)
    plan = settle_plan(phys, params, d0, at)
    d0 = d0.replace(ctrl=plan.hold)
    settled = run(phys, params, d0, plan).d
    start = released(phys, settled, d0)

    def one(i):
        return centre(phys, run(phys, params, pushed(phys, start, push(i)), push_plan(plan)).d)

    return settled, jax.vmap(one)(jnp.arange(PUSHES))
