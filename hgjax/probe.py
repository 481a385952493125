"""One haptic probe of every finger, and the first touch (SPEC §2–§3), for one trial.

A probe moves a fingertip from its contact x with normal n: retract along n by the
clearance, translate by the commanded Δx, approach back along −n up to `approach_max`.
The touch is the first hit of that path with the object's true mesh (a translation
that runs into the surface touches there). The touch then has to be reachable: IK of
the finger puts the tip on it within `ik_tol`, and no link's centre line passes
through the object. Anything else is a failed probe and the finger stays where it was.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hgjax import geometry, kinematics
from hgjax.geometry import Triangles
from hgjax.kinematics import Hand
from hgjax.params import ControllerParams
from hgjax.scene import CLOSE_DELTA, DOFS_PER_FINGER, OPEN_POSE

CLOSE_SAMPLES = 48
"""Points along the closing motion whose tip polyline is cast for the first touch."""


class Pose(NamedTuple):
    """Where the object is in the world."""

    rot: jnp.ndarray  # (3, 3) object-to-world rotation
    pos: jnp.ndarray  # (3,) m


class Touch(NamedTuple):
    """Result of one probe of k fingers."""

    ok: jnp.ndarray  # (k,) bool: touched, reachable, links clear
    x: jnp.ndarray  # (k, 3) the new contact (the old one where not ok), m
    n: jnp.ndarray  # (k, 3) its true outward normal (before sensing noise)
    q: jnp.ndarray  # (nq,) joint angles; unchanged for fingers that failed
    path: jnp.ndarray  # (k,) length of the fingertip's motion, m
    reach_failed: jnp.ndarray  # (k,) bool: a surface was found but IK or a link said no


def _cast(tris, pose, origin, direction, length):
    return geometry.cast_world(tris, pose.rot, pose.pos, origin, direction, length)


def _unit(v):
    norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return jnp.where(norm > 1e-12, v / jnp.where(norm > 1e-12, norm, 1.0), 0.0), norm[..., 0]


def links_clear(hand: Hand, tris: Triangles, pose: Pose, q, params: ControllerParams):
    """Per finger (k,): no link centre line (MCP→PIP→DIP→tip) passes through the object.

    The last `link_margin` of the distal segment is left out: that end touches.
    """
    pts = kinematics.link_points(hand, q)  # (k, 4, 3)
    a, b = pts[:, :-1].reshape(-1, 3), pts[:, 1:].reshape(-1, 3)
    direction, length = _unit(b - a)
    last = (jnp.arange(a.shape[0]) % 3) == 2
    length = jnp.where(last, jnp.maximum(length - params.link_margin, 0.0), length)
    hit = _cast(tris, pose, a, direction, length).hit
    return ~jnp.any(hit.reshape(pts.shape[0], 3), axis=1)


def _reach(hand, tris, pose, q, target, want, params):
    """IK to the targets of the fingers in `want`; per-finger success and the new q."""
    q_new, err = kinematics.ik(hand, q, target)
    ok = want & (err < params.ik_tol)
    keep = jnp.repeat(ok, DOFS_PER_FINGER)
    q_new = jnp.where(keep, q_new, q)
    ok = ok & links_clear(hand, tris, pose, q_new, params)
    return ok, jnp.where(jnp.repeat(ok, DOFS_PER_FINGER), q_new, q)


def probe(hand: Hand, tris: Triangles, pose: Pose, q, x, n, dx, move, params: ControllerParams):
    """Probe with the fingers in `move` (k,) from contacts x, n (k, 3) by dx (k, 3)."""
    start = x + params.clearance * n
    t_dir, t_len = _unit(dx)
    blocked = _cast(tris, pose, start, t_dir, t_len)
    a = _cast(tris, pose, start + dx, -n, jnp.full(x.shape[:1], params.approach_max, x.dtype))
    touched = move & (blocked.hit | a.hit)
    x_new = jnp.where(blocked.hit[:, None], start + blocked.dist[:, None] * t_dir,
                      start + dx - a.dist[:, None] * n)
    n_new = jnp.where(blocked.hit[:, None], blocked.normal, a.normal)
    path = params.clearance + jnp.where(blocked.hit, blocked.dist, t_len + a.dist)
    ok, q_new = _reach(hand, tris, pose, q, jnp.where(touched[:, None], x_new, x), touched, params)
    return Touch(
        ok=ok,
        x=jnp.where(ok[:, None], x_new, x),
        n=jnp.where(ok[:, None], n_new, n),
        q=q_new,
        path=jnp.where(move, path, 0.0),
        reach_failed=touched & ~ok,
    )


def first_touch(hand: Hand, tris: Triangles, pose: Pose, params: ControllerParams):
    """Flex the open hand along its closing motion until each fingertip meets the object.

    Returns a `Touch` (`ok` false for a finger that met nothing, or whose touch is out
    of reach) and whether the open hand was already clear of the object.
    """
    k = hand.tip_site.shape[0]
    dtype = tris.v0.dtype
    q0 = jnp.tile(jnp.asarray(OPEN_POSE, dtype), k)
    ts = jnp.linspace(0.0, 1.0, CLOSE_SAMPLES, dtype=dtype)
    qs = q0[None] + ts[:, None] * jnp.tile(jnp.asarray(CLOSE_DELTA, dtype), k)[None]  # (S, nq)
    tips = jax.vmap(lambda q: kinematics.fingertips(hand, q))(qs)  # (S, k, 3)
    a, b = tips[:-1], tips[1:]
    direction, length = _unit(b - a)  # (S-1, k, 3), (S-1, k)
    hits = _cast(tris, pose, a.reshape(-1, 3), direction.reshape(-1, 3), length.reshape(-1))
    hit = hits.hit.reshape(length.shape)
    seg = jnp.argmax(hit, axis=0)  # first segment that hits, per finger
    fingers = jnp.arange(k)
    met = hit[seg, fingers]
    x = a[seg, fingers] + hits.dist.reshape(length.shape)[seg, fingers][:, None] * direction[seg, fingers]
    n = hits.normal.reshape(length.shape + (3,))[seg, fingers]
    # Warm-start IK from the sampled pose just before the touch, finger by finger.
    q_start = _blend(qs, seg)
    path = jnp.sum(jnp.where(jnp.arange(length.shape[0])[:, None] < seg[None], length, 0.0), axis=0)
    path = path + hits.dist.reshape(length.shape)[seg, fingers]
    clear = links_clear(hand, tris, pose, q0, params)
    ok, q = _reach(hand, tris, pose, q_start, x, met, params)
    touch = Touch(ok=ok, x=x, n=n, q=q, path=path, reach_failed=met & ~ok)
    return touch, jnp.all(clear)


def _blend(qs, seg):
    """Joint angles taking finger i's DoFs from sample seg[i] (nq,)."""
    k = seg.shape[0]
    per = qs.reshape(qs.shape[0], k, DOFS_PER_FINGER)
    return per[seg, jnp.arange(k)].reshape(-1)
