"""Finger kinematics through MJX: forward kinematics, IK, and the points of each link.

The hand is fixed and the object never enters its kinematics, so one MJX model of the
hand serves every scene. Fingertip targets are reached by damped least squares on each
finger's 4-DOF chain, clamped to the joint limits; a target left farther than `ik_tol`
is out of reach. Each iteration is one `mjx.kinematics`; the Jacobian comes from the
joint axes and anchors it computes (every joint of the hand is a hinge), which is what
`mjx.jac` gives without the centre-of-mass pass (`mjx.com_pos`) it needs.
"""

from __future__ import annotations

import contextlib
import io
from typing import NamedTuple

import jax
import jax.numpy as jnp

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints a line per missing optional backend
    from mujoco import mjx

from scenes import scene

IK_ITERATIONS = 8
PITCH_WEIGHT = 0.02
"""Metres per radian of distal pitch error, when IK also holds the fingertip's axis."""
IK_UNROLL = 1
"""IK iterations unrolled per loop trip of `lax.scan` (True: all)."""
IK_DAMPING = 1e-3
"""λ of damped least squares (m): keeps the step finite near singular poses."""


class Hand(NamedTuple):
    """The MJX hand and the ids the rollout needs."""

    model: mjx.Model
    tip_site: jnp.ndarray  # (k,) int32
    link_body: jnp.ndarray  # (k, 3) int32: proximal, middle, distal
    joint: jnp.ndarray  # (k, n) int32: each finger's hinges, in dof order
    lower: jnp.ndarray  # (nq,) rad
    upper: jnp.ndarray  # (nq,) rad


def make_hand() -> Hand:
    m = scene.hand_model()
    info = scene.hand_info(m)
    return Hand(
        model=mjx.put_model(m),
        tip_site=jnp.asarray(info.tip_site),
        link_body=jnp.asarray(info.link_body),
        joint=jnp.asarray(info.joint),
        lower=jnp.asarray(info.lower),
        upper=jnp.asarray(info.upper),
    )


@jax.jit  # traced once, then reused by every call site (first touch, probe): half the trace
def _data(hand: Hand, q: jnp.ndarray) -> mjx.Data:
    d = mjx.make_data(hand.model).replace(qpos=q.astype(hand.model.qpos0.dtype))
    return mjx.kinematics(hand.model, d)


def hinge_jacobian(hand: Hand, d: mjx.Data, finger: int, point: jnp.ndarray) -> jnp.ndarray:
    """d point / d q (3, n) of a point moving with `finger`'s distal link, over that
    finger's n hinges: column j is axis_j × (point − anchor_j), from `mjx.kinematics`."""
    joint = hand.joint[finger]
    return jnp.cross(d.xaxis[joint], point - d.xanchor[joint]).T


def _points(hand: Hand, d: mjx.Data) -> jnp.ndarray:
    return jnp.concatenate([d.xpos[hand.link_body], d.site_xpos[hand.tip_site][:, None]], axis=1)


def link_points(hand: Hand, q: jnp.ndarray) -> jnp.ndarray:
    """Each finger's chain of joint centres and tip (k, 4, 3): MCP, PIP, DIP, tip."""
    return _points(hand, _data(hand, q))


def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """x with a x = b, for a small symmetric positive definite a (n, n): Cholesky, unrolled.

    Plain arithmetic, so it fuses with the rest of an IK step instead of becoming a
    LAPACK or cuSOLVER call per finger per iteration.
    """
    n = a.shape[-1]
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        d = jnp.sqrt(a[j, j] - sum(low[j][m] ** 2 for m in range(j)))
        low[j][j] = d
        for i in range(j + 1, n):
            low[i][j] = (a[i, j] - sum(low[i][m] * low[j][m] for m in range(j))) / d
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(low[i][m] * y[m] for m in range(i))) / low[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(low[m][i] * x[m] for m in range(i + 1, n))) / low[i][i]
    return jnp.stack(x)


class Reach(NamedTuple):
    """Where IK left the fingers."""

    q: jnp.ndarray  # (nq,) joint angles within the limits, rad
    points: jnp.ndarray  # (k, 4, 3) `link_points` at q
    err: jnp.ndarray  # (k,) remaining tip distance to target, m


def ik(hand: Hand, q0: jnp.ndarray, targets: jnp.ndarray, pitch=None, pitch_weight=None) -> Reach:
    """Joint angles that put each fingertip on its target.

    Args:
      q0: starting joint angles (nq,), rad (warm start: the current pose).
      targets: fingertip targets (k, 3), m.
      pitch: optional (k,) target of each finger's distal flexion angle, MCP + PIP + DIP
        (rad; pi/2 points the fingertip straight at the other finger). The finger's
        redundant DoF then holds the fingertip's axis, as a poking finger does.
      pitch_weight: metres per radian of pitch error (default `PITCH_WEIGHT`); may be
        traced, and 0 is exactly IK without a pitch target (the zero row drops out of
        the damped least squares).

    One `mjx.kinematics` per iteration, `IK_ITERATIONS` + 1 in all: the last measures
    where the fingers ended and takes no step. A single kinematics call site keeps the
    compiled program small wherever IK is used.
    """
    k, n = targets.shape[0], scene.DOFS_PER_FINGER
    dtype = q0.dtype
    if pitch is not None:
        w = jnp.asarray(PITCH_WEIGHT if pitch_weight is None else pitch_weight, dtype)
        row = w * jnp.array([0.0, 1.0, 1.0, 1.0], dtype)
    # Limits in q's dtype: float64 limits would promote a float32 carry (x64 on).
    lower, upper = hand.lower.astype(dtype), hand.upper.astype(dtype)

    def body(carry, last):
        q, _ = carry
        d = _data(hand, q)
        pts = _points(hand, d).astype(dtype)
        dq = []
        for i in range(k):
            tip = pts[i, -1]
            J = hinge_jacobian(hand, d, i, tip).astype(dtype)  # (3, n): this finger's dofs
            e = targets[i] - tip
            if pitch is not None:
                J = jnp.concatenate([J, row[None]])
                e = jnp.append(e, w * (pitch[i] - jnp.sum(q[i * n + 1 : (i + 1) * n])))
            A = J @ J.T + IK_DAMPING**2 * jnp.eye(J.shape[0], dtype=dtype)
            dq.append(J.T @ spd_solve(A, e))
        q_next = jnp.clip(q + jnp.concatenate(dq), lower, upper)
        return (jnp.where(last, q, q_next), pts), None

    lasts = jnp.arange(IK_ITERATIONS + 1) == IK_ITERATIONS
    zeros = jnp.zeros((k, hand.link_body.shape[1] + 1, 3), dtype)
    (q, pts), _ = jax.lax.scan(body, (q0, zeros), lasts, unroll=IK_UNROLL)
    return Reach(q=q, points=pts, err=jnp.linalg.norm(pts[:, -1] - targets, axis=-1))
