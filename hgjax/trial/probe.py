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


def probe(model: Model, params: ControllerParams, pose: Pose, at: Contact, dx, move) -> Touch:
    """Probe with the fingers in `move` (k,) from their contacts `at` by dx (k, 3), m."""
    q, x, n = at
    start = x + params.clearance * n
    t_dir, t_len = _unit(dx)
    reach = jnp.full(x.shape[:1], params.approach_max, x.dtype)
    depth = params.clearance + t_len  # a step past an edge ends about this far beyond it
    low = start + dx - depth[:, None] * n
    # The translation, the approach and the wrap round an edge, cast together.
    k = x.shape[0]
    hits = _cast(
        model,
        pose,
        jnp.concatenate([start, start + dx, low]),
        jnp.concatenate([t_dir, -n, -t_dir]),
        jnp.concatenate([t_len, reach, t_len + params.clearance]),
    )
    blocked, a, wrap = (jax.tree.map(lambda v, i=i: v[i * k : (i + 1) * k], hits) for i in range(3))
    # First what the motion ran into, then the approach, then the wrap round an edge.
    first_b = blocked.hit
    first_a = ~first_b & a.hit
    first_w = ~first_b & ~a.hit & wrap.hit
    touched = move & (first_b | first_a | first_w)
    x_new = jnp.where(
        first_b[:, None],
        start + blocked.dist[:, None] * t_dir,
        jnp.where(
            first_a[:, None], start + dx - a.dist[:, None] * n, low - wrap.dist[:, None] * t_dir
        ),
    )
    n_new = jnp.where(
        first_b[:, None], blocked.normal, jnp.where(first_a[:, None], a.normal, wrap.normal)
    )
    # A missed approach goes the whole way down and back up to the wrap's depth.
    missed = 2 * params.approach_max - depth + wrap.dist
    path = params.clearance + jnp.where(
        first_b, blocked.dist, t_len + jnp.where(first_a, a.dist, missed)
    )
    reach = kinematics.ik(model.hand, q, jnp.where(touched[:, None], x_new, x))
    ok, q_new = _accept(model, params, pose, q, reach, touched)
    return Touch(
        ok=ok,
        at=Contact(q=q_new, x=jnp.where(ok[:, None], x_new, x), n=jnp.where(ok[:, None], n_new, n)),
        path=jnp.where(move, path, 0.0),
        reach_failed=touched & ~ok,
    )


def first_touch(model: Model, params: ControllerParams, pose: Pose) -> tuple[Touch, jnp.ndarray]:
    """Close the open hand until each fingertip meets the object.

    Each fingertip moves in a straight line from its open position toward the other
    finger (`scene.OPEN_TIP`); the touch is that line's first hit with the mesh. IK
    follows the line in `APPROACH_STAGES` waypoints from the open pose, the distal link
    held along the line, then settles the tip on the touch without that hold.

    Returns a `Touch` (`ok` false for a finger that met nothing, or whose touch is out
    of reach) and whether the open hand is clear of the object.
    """
    dtype = model.objects.v0.dtype
    q0 = jnp.asarray(open_pose(), dtype)
    open_pts = jnp.asarray(open_points(), dtype)  # (k, 4, 3)
    start = open_pts[:, -1]
    direction, length = _unit(start * jnp.array([-1.0, 0.0, 0.0], dtype))  # toward x = 0
    # The closing lines and the open hand's links, cast together.
    links = _link_rays(open_pts, params)
    k = start.shape[0]
    hits = _cast(
        model,
        pose,
        *(jnp.concatenate([v, w]) for v, w in zip((start, direction, length), links, strict=True)),
    )
    hit = jax.tree.map(lambda v: v[:k], hits)
    open_clear = _clear(hits.hit[k:], open_pts)
    x = jnp.where(hit.hit[:, None], start + hit.dist[:, None] * direction, start)
    pitch = jnp.full(x.shape[:1], jnp.pi / 2, dtype)  # fingertip axis along the closing line
    frac = jnp.arange(1, APPROACH_STAGES + 1, dtype=dtype) / APPROACH_STAGES
    targets = jnp.concatenate([start + frac[:, None, None] * (x - start), x[None]])
    weights = jnp.append(jnp.full(APPROACH_STAGES, PITCH_WEIGHT, dtype), 0.0)

    def stage(q, waypoint):
        target, weight = waypoint
        reach = kinematics.ik(model.hand, q, target, pitch, weight)
        return reach.q, reach

    _, stages = jax.lax.scan(stage, q0, (targets, weights))
    last = jax.tree.map(lambda a: a[-1], stages)
    ok, q = _accept(model, params, pose, stages.q[-2], last, hit.hit)
    touch = Touch(ok=ok, at=Contact(q, x, hit.normal), path=hit.dist, reach_failed=hit.hit & ~ok)
    return touch, jnp.all(open_clear)
