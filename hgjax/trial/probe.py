"""One haptic probe of every finger, and the first touch (SPEC §2–§3), for one trial.

A probe moves a fingertip from its contact x with normal n: retract along n by the
clearance, translate by the commanded Δx, approach back along −n up to `approach_max`.
The touch is the first hit of that path with the object's true mesh (a translation
that runs into the surface touches there). A step past a convex edge finds nothing on
the approach; the fingertip then wraps round the edge: from |Δx| + clearance below
where the approach began it moves back along −Δx (up to |Δx| + clearance) and touches
the face beyond. The touch then has to be reachable: IK of
the finger puts the tip on it within `ik_tol`, and no link's centre line passes
through the object. Anything else is a failed probe and the finger stays where it was.

Every function here is for one trial and takes the model first (`model.Model`): the hand,
the stack of objects (the trial's is `pose.obj`) and how casts are made.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hgjax.trial import geometry, kinematics
from hgjax.trial.controller import safe_unit
from hgjax.trial.kinematics import PITCH_WEIGHT
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams
from scenes.scene import APPROACH_STAGES, DOFS_PER_FINGER, open_points, open_pose

TINY = 1e-12
"""Below this length (m) a motion has no direction."""


class Pose(NamedTuple):
    """Which object of the stack it is, and where it is in the world."""

    rot: jnp.ndarray  # (3, 3) object-to-world rotation
    pos: jnp.ndarray  # (3,) m
    obj: jnp.ndarray  # () int32 index into the model's stack of objects


class Contact(NamedTuple):
    """Where k fingers touch the object."""

    q: jnp.ndarray  # (nq,) joint angles, rad
    x: jnp.ndarray  # (k, 3) contact points, m
    n: jnp.ndarray  # (k, 3) outward unit normals there (a trial keeps the sensed ones)


class Touch(NamedTuple):
    """Result of one probe of k fingers."""

    ok: jnp.ndarray  # (k,) bool: touched, reachable, links clear
    at: Contact  # the new contacts, the old ones where not ok; true normals (no noise)
    path: jnp.ndarray  # (k,) length of the fingertip's motion, m
    reach_failed: jnp.ndarray  # (k,) bool: a surface was found but IK or a link said no
    time: jnp.ndarray | None = None  # () s the probe took in physics sensing; None: the
    # time model's (path / speed + dwell, `rollout`)


def _cast(model: Model, pose: Pose, origin, direction, length) -> geometry.Hit:
    return geometry.cast_world_in(
        model.objects, pose.obj, pose.rot, pose.pos, origin, direction, length, model.clustered
    )


def _unit(v):
    return safe_unit(v, TINY)


def links_clear(model: Model, params: ControllerParams, pose: Pose, points):
    """Per finger (k,): no link centre line (MCP→PIP→DIP→tip) passes through the object.

    `points` (k, 4, 3) are the fingers' `kinematics.link_points`. The last `link_margin`
    of the distal segment is left out: that end touches.
    """
    hit = _cast(model, pose, *_link_rays(points, params)).hit
    return _clear(hit, points)


def _link_rays(points, params: ControllerParams):
    """The rays of `links_clear`: origins, unit directions and lengths, 3 per finger."""
    a, b = points[:, :-1].reshape(-1, 3), points[:, 1:].reshape(-1, 3)
    direction, length = _unit(b - a)
    last = (jnp.arange(a.shape[0]) % 3) == 2
    return a, direction, jnp.where(last, jnp.maximum(length - params.link_margin, 0.0), length)


def _clear(hit, points):
    """Per finger: none of its link rays hit."""
    return ~jnp.any(hit.reshape(points.shape[0], 3), axis=1)


def _accept(model, params, pose, q, reach: kinematics.Reach, want):
    """Per-finger success of an IK `reach` for the fingers in `want`, and the new q:
    the tip on its target within `ik_tol` and the links clear; a failed finger keeps q."""
    ok = want & (reach.err < params.ik_tol) & links_clear(model, params, pose, reach.points)
    return ok, jnp.where(jnp.repeat(ok, DOFS_PER_FINGER), reach.q, q)


OPEN, CLOSE, SEARCH = 0, 1, 2
"""A trial's stages, as `touch` takes them: the open hand's links checked against the
object, the hand closed to its first touch, then the search's probes."""


class _Rays(NamedTuple):
    """The 3k rays of a touch's cast, three blocks of k (one ray per finger each)."""

    origin: jnp.ndarray  # (3k, 3) m
    direction: jnp.ndarray  # (3k, 3) unit
    length: jnp.ndarray  # (3k,) m


def touch(model: Model, params: ControllerParams, pose: Pose, at: Contact, dx, move, stage):
    """One touch of a trial at its `stage` (OPEN, CLOSE or SEARCH; may be traced), and
    whether the open hand is clear of the object (per trial, meaningful after OPEN).

    OPEN casts the open hand's links (`links_clear` of `open_points`); its touch is no
    touch (`ok` false everywhere). CLOSE is `first_touch`'s touch; SEARCH is `probe`'s
    probe of the fingers in `move` by dx (k, 3) from their contacts `at`. Every stage
    casts its rays through one cast, reaches through one approach loop (CLOSE's
    waypoints; no trip at the other stages) and one IK, and checks its links through one
    more cast, so that a program stepping trials at every stage at once (`rollout.step`)
    holds each of them once.
    """
    dtype = at.x.dtype
    k = at.x.shape[0]
    opening, closing, search = stage == OPEN, stage == CLOSE, stage == SEARCH
    open_pts = jnp.asarray(open_points(), dtype)  # (k, 4, 3)
    start, c_dir, c_len = _closing_lines(open_pts)
    probe_rays, plan = _probe_rays(params, at, dx)
    none = jnp.zeros(k, dtype)
    close_rays = _Rays(
        jnp.concatenate([start, start, start]),
        jnp.concatenate([c_dir, c_dir, c_dir]),
        jnp.concatenate([c_len, none, none]),  # the closing line, then two rays of no length
    )
    open_rays = _Rays(*_link_rays(open_pts, params))
    rays = jax.tree.map(
        lambda o, c, p: jnp.where(opening, o, jnp.where(closing, c, p)),
        open_rays,
        close_rays,
        probe_rays,
    )
    hits = _cast(model, pose, *rays)
    clear = jnp.all(_clear(hits.hit, open_pts))
    blocked = jax.tree.map(lambda v: v[:k], hits)
    found = _probe_found(params, plan, hits, move)
    # Where CLOSE meets the object: the closing line's first hit (else its start).
    closed_x = jnp.where(blocked.hit[:, None], start + blocked.dist[:, None] * c_dir, start)
    touched = jnp.where(closing, blocked.hit, jnp.where(search, found.touched, False))
    # CLOSE follows its line in `APPROACH_STAGES` waypoints, the distal link held along
    # it, then settles the tip without that hold; a probe reaches its touch at once.
    frac = jnp.arange(1, APPROACH_STAGES + 1, dtype=dtype) / APPROACH_STAGES
    waypoints = start + frac[:, None, None] * (closed_x - start)
    target = jnp.where(closing, closed_x, jnp.where(touched[:, None], found.x, at.x))
    q0 = jnp.asarray(open_pose(), dtype)
    keep, reach = _reach(
        model.hand,
        jnp.where(closing, q0, at.q),
        waypoints,
        jnp.where(closing, APPROACH_STAGES, 0),
        target,
    )
    ok, q_new = _accept(model, params, pose, keep, reach, touched)
    first = Touch(
        ok=ok,
        at=Contact(q_new, closed_x, blocked.normal),
        path=blocked.dist,
        reach_failed=touched & ~ok,
    )
    probed = Touch(
        ok=ok,
        at=Contact(
            q=q_new,
            x=jnp.where(ok[:, None], found.x, at.x),
            n=jnp.where(ok[:, None], found.n, at.n),
        ),
        path=jnp.where(move, found.path, 0.0),
        reach_failed=touched & ~ok,
    )
    return jax.tree.map(lambda c, p: jnp.where(closing, c, p), first, probed), clear


def _closing_lines(open_pts):
    """Each fingertip's closing line from the open hand toward the other finger (toward
    x = 0): start (k, 3), unit direction (k, 3), length (k,)."""
    start = open_pts[:, -1]
    direction, length = _unit(start * jnp.array([-1.0, 0.0, 0.0], start.dtype))
    return start, direction, length


class _Plan(NamedTuple):
    """A probe's path before the cast: where it starts and how it moves."""

    start: jnp.ndarray  # (k, 3) the retracted tip, m
    dx: jnp.ndarray  # (k, 3) the translation, m
    t_dir: jnp.ndarray  # (k, 3) its unit direction
    t_len: jnp.ndarray  # (k,) its length, m
    n: jnp.ndarray  # (k, 3) the normals it retracts along
    depth: jnp.ndarray  # (k,) how far beyond an edge a step past it ends, m
    low: jnp.ndarray  # (k, 3) where the wrap round an edge starts, m


def _probe_rays(params: ControllerParams, at: Contact, dx) -> tuple[_Rays, _Plan]:
    """A probe's rays: the translation, the approach and the wrap round an edge."""
    _, x, n = at
    start = x + params.clearance * n
    t_dir, t_len = _unit(dx)
    reach = jnp.full(x.shape[:1], params.approach_max, x.dtype)
    depth = params.clearance + t_len  # a step past an edge ends about this far beyond it
    low = start + dx - depth[:, None] * n
    rays = _Rays(
        jnp.concatenate([start, start + dx, low]),
        jnp.concatenate([t_dir, -n, -t_dir]),
        jnp.concatenate([t_len, reach, t_len + params.clearance]),
    )
    return rays, _Plan(start, dx, t_dir, t_len, n, depth, low)


class _Found(NamedTuple):
    touched: jnp.ndarray  # (k,) bool a finger in `move` met the surface
    x: jnp.ndarray  # (k, 3) where, m
    n: jnp.ndarray  # (k, 3) the true normal there
    path: jnp.ndarray  # (k,) the length of the tip's motion, m


def _probe_found(params: ControllerParams, plan: _Plan, hits: geometry.Hit, move) -> _Found:
    """What a probe's cast found: first what the motion ran into, then the approach,
    then the wrap round an edge."""
    k = plan.start.shape[0]
    blocked, a, wrap = (jax.tree.map(lambda v, i=i: v[i * k : (i + 1) * k], hits) for i in range(3))
    first_b = blocked.hit
    first_a = ~first_b & a.hit
    first_w = ~first_b & ~a.hit & wrap.hit
    x_new = jnp.where(
        first_b[:, None],
        plan.start + blocked.dist[:, None] * plan.t_dir,
        jnp.where(
            first_a[:, None],
            plan.start + plan.dx - a.dist[:, None] * plan.n,
            plan.low - wrap.dist[:, None] * plan.t_dir,
        ),
    )
    n_new = jnp.where(
        first_b[:, None], blocked.normal, jnp.where(first_a[:, None], a.normal, wrap.normal)
    )
    # A missed approach goes the whole way down and back up to the wrap's depth.
    missed = 2 * params.approach_max - plan.depth + wrap.dist
    path = params.clearance + jnp.where(
        first_b, blocked.dist, plan.t_len + jnp.where(first_a, a.dist, missed)
    )
    return _Found(move & (first_b | first_a | first_w), x_new, n_new, path)


def _reach(hand, q, waypoints, approach, target):
    """IK from q through the first `approach` (may be traced) of `waypoints` (S, k, 3),
    the fingertip's axis held along the closing line, then to `target` (k, 3) without
    that hold, each from where the last left the fingers: the joint angles before the
    last IK, and its `kinematics.Reach`. A probe (`approach` 0) is one IK."""
    pitch = jnp.full(waypoints.shape[1:2], jnp.pi / 2, q.dtype)  # along the closing line
    weight = jnp.asarray(PITCH_WEIGHT, q.dtype)

    def body(c):
        i, q = c
        return i + 1, kinematics.ik(hand, q, waypoints[i], pitch, weight).q

    _, q = jax.lax.while_loop(lambda c: c[0] < approach, body, (0, q))
    return q, kinematics.ik(hand, q, target)


def probe(model: Model, params: ControllerParams, pose: Pose, at: Contact, dx, move) -> Touch:
    """Probe with the fingers in `move` (k,) from their contacts `at` by dx (k, 3), m."""
    return touch(model, params, pose, at, dx, move, SEARCH)[0]


def opening(dtype) -> Contact:
    """The open hand as a trial's contacts before its first touch: the open pose, the
    fingertips where they are, no normals."""
    tips = jnp.asarray(open_points(), dtype)[:, -1]
    return Contact(q=jnp.asarray(open_pose(), dtype), x=tips, n=jnp.zeros_like(tips))


def first_touch(model: Model, params: ControllerParams, pose: Pose) -> tuple[Touch, jnp.ndarray]:
    """Close the open hand until each fingertip meets the object.

    Each fingertip moves in a straight line from its open position toward the other
    finger (`scene.OPEN_TIP`); the touch is that line's first hit with the mesh. IK
    follows the line in `APPROACH_STAGES` waypoints from the open pose, the distal link
    held along the line, then settles the tip on the touch without that hold.

    Returns a `Touch` (`ok` false for a finger that met nothing, or whose touch is out
    of reach) and whether the open hand is clear of the object: `touch` at OPEN, then
    at CLOSE, as a trial takes them.
    """
    at = opening(model.objects.v0.dtype)
    dx, move = jnp.zeros_like(at.x), jnp.ones(at.x.shape[:1], bool)
    _, clear = touch(model, params, pose, at, dx, move, OPEN)
    closed, _ = touch(model, params, pose, at, dx, move, CLOSE)
    return closed, clear
