"""Finger kinematics: forward kinematics of the hinge chains, IK, and the points of each link.

The hand is fixed and the object never enters its kinematics, so one hand serves every
scene. Each finger is a serial chain of hinged bodies below a fixed base; `forward` walks
it with MJX's own formulas (`mjx.kinematics` for a hinge: the body's frame from its
parent's, the anchor and axis, then the joint's rotation), in MJX's order and dtype, so it
agrees with MJX to float32 rounding. Written for this chain alone it is a few dozen
operations where `mjx.kinematics` of the whole model is thousands (every body, geom and
site of any joint type, and a full `mjx.Data`): a quarter of the compiled trial program.
Fingertip targets are reached by damped least squares on each finger's 4-DOF chain,
clamped to the joint limits; a target left farther than `ik_tol` is out of reach. The
Jacobian comes from the hinges' world axes and anchors: what `mjx.jac` gives without the
centre-of-mass pass it needs.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from scenes import scene

IK_ITERATIONS = 8
PITCH_WEIGHT = 0.02
"""Metres per radian of distal pitch error, when IK also holds the fingertip's axis."""
IK_UNROLL = 1
"""IK iterations unrolled per loop trip of `lax.scan` (True: all)."""
IK_DAMPING = 1e-3
"""λ of damped least squares (m): keeps the step finite near singular poses."""


class Hand(NamedTuple):
    """The hand's fingers as hinge chains (k fingers, n hinged bodies each, base to tip),
    in MJX's dtype (float32), and the joint limits."""

    base_pos: jnp.ndarray  # (k, 3) world position of each finger's base (its first body's parent)
    base_quat: jnp.ndarray  # (k, 4) world orientation of the base, wxyz
    body_pos: jnp.ndarray  # (k, n, 3) each hinged body's position in its parent's frame
    body_quat: jnp.ndarray  # (k, n, 4) its orientation there
    jnt_pos: jnp.ndarray  # (k, n, 3) its hinge's anchor in the body's frame
    jnt_axis: jnp.ndarray  # (k, n, 3) its hinge's unit axis in the body's frame
    qpos0: jnp.ndarray  # (k, n) the joint angles at which the bodies sit as in the model
    tip_pos: jnp.ndarray  # (k, 3) the fingertip site in the last body's frame
    lower: jnp.ndarray  # (nq,) rad; q is finger-major: finger i's hinges are q[i n : (i + 1) n]
    upper: jnp.ndarray  # (nq,) rad


def make_hand(m: mujoco.MjModel | None = None, tip_sites=None) -> Hand:
    """A hand as hinge chains: `m`, by default the hand of `scenes/hand.xml`
    (`scene.hand_model`), whose points "tip" are the sites `tip_sites` (ids, one per
    finger; default `scene.hand_info`'s tip sites, the very ends of the fingertips).

    Raises ValueError for a hand that is not k serial chains of one hinge per body, the
    link bodies of `scene.hand_info` the last three of each and its tip site on the last
    or on a body fixed to it.
    """
    m = scene.hand_model() if m is None else m
    info = scene.hand_info(m)
    if tip_sites is not None:
        info = dataclasses.replace(info, tip_site=np.asarray(tip_sites, np.int32))
    chains = info.joint  # (k, n) joint ids, dof order
    bodies = m.jnt_bodyid[chains]
    serial = (m.body_parentid[bodies[:, 1:]] == bodies[:, :-1]).all()
    one_each = len(set(bodies.ravel())) == bodies.size
    in_order = (m.jnt_qposadr[chains] == np.arange(chains.size).reshape(chains.shape)).all()
    links = (info.link_body == bodies[:, -3:]).all()
    last = bodies[:, -1]
    tips = all(_fixed_to(m, m.site_bodyid[s], b) for s, b in zip(info.tip_site, last, strict=True))
    if not (serial and one_each and in_order and links and tips):
        raise ValueError("the hand must be serial chains of one hinge per body, tips on the last")
    base = m.body_parentid[bodies[:, 0]]
    if (m.body_jntnum[base] != 0).any() or (m.body_parentid[base] != 0).any():
        raise ValueError("each finger's base must be a fixed body of the world")
    # Put on the device as they are: `jnp.asarray` would compile a small XLA program for
    # each shape before the trials' own (PERFORMANCE.md v23).
    f32 = lambda a: jax.device_put(np.asarray(a, np.float32))  # noqa: E731  MJX's dtype
    # A fixed body of the world sits where its own offset puts it: MJX's products with the
    # world's identity frame give these same bits.
    return Hand(
        base_pos=f32(m.body_pos[base]),
        base_quat=f32(m.body_quat[base]),
        body_pos=f32(m.body_pos[bodies]),
        body_quat=f32(m.body_quat[bodies]),
        jnt_pos=f32(m.jnt_pos[chains]),
        jnt_axis=f32(m.jnt_axis[chains]),
        qpos0=f32(m.qpos0[m.jnt_qposadr[chains]]),
        tip_pos=f32(_site_in_body(m, info.tip_site, bodies[:, -1])),
        lower=jax.device_put(info.lower),
        upper=jax.device_put(info.upper),
    )


def _fixed_to(m: mujoco.MjModel, body: int, last: int) -> bool:
    """Whether `body` is `last` or a descendant of it joined by no joint."""
    while body != last:
        if body == 0 or m.body_jntnum[body]:
            return False
        body = m.body_parentid[body]
    return True


def _site_in_body(m: mujoco.MjModel, sites, bodies) -> np.ndarray:
    """Each site's position in the frame of its finger's last body (k, 3): the model's own
    offset for a site of that body, else where the kinematics at qpos0 put it there."""
    if (m.site_bodyid[sites] == bodies).all():
        return m.site_pos[sites]
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    rot = d.xmat[bodies].reshape(-1, 3, 3)
    return np.einsum("kji,kj->ki", rot, d.site_xpos[sites] - d.xpos[bodies])


def _rotate(vec, quat):
    """vec (3,) rotated by the unit quaternion quat (4,): `mjx` `math.rotate`, term for term."""
    s, u = quat[0], quat[1:]
    r = 2 * (jnp.dot(u, vec) * u) + (s * s - jnp.dot(u, u)) * vec
    return r + 2 * s * jnp.cross(u, vec)


def _quat_mul(u, v):
    """The quaternion product u v (wxyz): `mjx` `math.quat_mul`, term for term."""
    return jnp.array([
        u[0] * v[0] - u[1] * v[1] - u[2] * v[2] - u[3] * v[3],
        u[0] * v[1] + u[1] * v[0] + u[2] * v[3] - u[3] * v[2],
        u[0] * v[2] - u[1] * v[3] + u[2] * v[0] + u[3] * v[1],
        u[0] * v[3] + u[1] * v[2] - u[2] * v[1] + u[3] * v[0],
    ])  # fmt: skip


class Frames(NamedTuple):
    """Where forward kinematics put each finger (k fingers, n hinges)."""

    anchor: jnp.ndarray  # (k, n, 3) each hinge's anchor in the world, m (MJX's xanchor)
    axis: jnp.ndarray  # (k, n, 3) each hinge's unit axis in the world (MJX's xaxis)
    pos: jnp.ndarray  # (k, n, 3) each hinged body's origin in the world, m (MJX's xpos)
    tip: jnp.ndarray  # (k, 3) the fingertip site, m (MJX's site_xpos)


def forward(hand: Hand, q: jnp.ndarray) -> Frames:
    """Forward kinematics of every finger at joint angles q (nq,), in the hand's dtype.

    Body by body from the base, as `mjx.kinematics` does for a hinge: the body's frame
    from its parent's, the hinge's anchor and axis in that frame, then the hinge's
    rotation about its anchor. The bodies are a `lax.scan`, not a Python loop: XLA:CPU
    fused the unrolled chain into every consumer of its results (15 copies of it in one
    IK step), which made IK's compile 4 times longer and its every step recompute it.
    """
    k, n = hand.qpos0.shape
    angle = q.astype(hand.qpos0.dtype).reshape(k, n) - hand.qpos0

    def finger(base_pos, base_quat, body_pos, body_quat, jnt_pos, jnt_axis, angle, tip_pos):
        def link(frame, body):
            pos, quat = frame
            body_pos, body_quat, jnt_pos, jnt_axis, angle = body
            pos = pos + _rotate(body_pos, quat)
            quat = _quat_mul(quat, body_quat)
            anchor = _rotate(jnt_pos, quat) + pos
            axis = _rotate(jnt_axis, quat)
            half = angle * 0.5
            quat = _quat_mul(quat, jnp.concatenate([jnp.cos(half)[None], jnt_axis * jnp.sin(half)]))
            pos = anchor - _rotate(jnt_pos, quat)
            return (pos, quat), (anchor, axis, pos, pos + _rotate(tip_pos, quat))

        # The tip is placed from every body's frame and the last kept (three rotations more a
        # call): the form whose sweeps were checked equal to MJX's, byte for byte.
        bodies = (body_pos, body_quat, jnt_pos, jnt_axis, angle)
        _, (anchor, axis, origin, tip) = jax.lax.scan(link, (base_pos, base_quat), bodies)
        return anchor, axis, origin, tip[-1]

    chains = (hand.base_pos, hand.base_quat, hand.body_pos, hand.body_quat, hand.jnt_pos,
              hand.jnt_axis, angle, hand.tip_pos)  # fmt: skip
    return Frames(*jax.vmap(finger)(*chains))


def hinge_jacobian(axis: jnp.ndarray, anchor: jnp.ndarray, point: jnp.ndarray) -> jnp.ndarray:
    """d point / d q (3, n) of a point moving with a finger's last body, over that
    finger's n hinges (world `axis` and `anchor` (n, 3), `Frames`): column j is
    axis_j × (point − anchor_j)."""
    return jnp.cross(axis, point - anchor).T


def _points(frames: Frames) -> jnp.ndarray:
    return jnp.concatenate([frames.pos[:, -3:], frames.tip[:, None]], axis=1)


def link_points(hand: Hand, q: jnp.ndarray) -> jnp.ndarray:
    """Each finger's chain of joint centres and tip (k, 4, 3): MCP, PIP, DIP, tip."""
    return _points(forward(hand, q))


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
        traced; 0 is IK without a pitch target in exact arithmetic (the zero row drops
        out of the damped least squares), not to the bit: the larger system rounds
        otherwise (6% of float32 joint angles differ, PERFORMANCE.md v24).

    One `forward` per iteration, `IK_ITERATIONS` + 1 in all: the last measures where
    the fingers ended and takes no step.
    """
    k, n = targets.shape[0], scene.DOFS_PER_FINGER
    dtype = q0.dtype
    if pitch is not None:
        w = jnp.asarray(PITCH_WEIGHT if pitch_weight is None else pitch_weight, dtype)
        row = w * jnp.array([0.0, 1.0, 1.0, 1.0], dtype)
    # Limits in q's dtype: float64 limits would promote a float32 carry (x64 on).
    lower, upper = hand.lower.astype(dtype), hand.upper.astype(dtype)

    def step(J, e):
        """One finger's damped least-squares step (n,) for its Jacobian J and error e."""
        A = J @ J.T + IK_DAMPING**2 * jnp.eye(J.shape[0], dtype=dtype)
        return J.T @ spd_solve(A, e)

    def body(carry, last):
        q, _ = carry
        frames = forward(hand, q)
        pts = _points(frames).astype(dtype)
        tips = pts[:, -1]
        # (k, 3, n): each finger's Jacobian over its own dofs; the fingers side by side.
        J = jax.vmap(hinge_jacobian)(frames.axis, frames.anchor, tips)
        J, e = J.astype(dtype), targets - tips
        if pitch is not None:
            J = jnp.concatenate([J, jnp.broadcast_to(row, (k, 1, n))], axis=1)
            held = jnp.sum(q.reshape(k, n)[:, 1:], axis=1)
            e = jnp.concatenate([e, (w * (pitch - held))[:, None]], axis=1)
        q_next = jnp.clip(q + jax.vmap(step)(J, e).reshape(-1), lower, upper)
        return (jnp.where(last, q, q_next), pts), None

    lasts = jnp.arange(IK_ITERATIONS + 1) == IK_ITERATIONS
    zeros = jnp.zeros((k, 4, 3), dtype)  # MCP, PIP, DIP, tip
    (q, pts), _ = jax.lax.scan(body, (q0, zeros), lasts, unroll=IK_UNROLL)
    return Reach(q=q, points=pts, err=jnp.linalg.norm(pts[:, -1] - targets, axis=-1))
