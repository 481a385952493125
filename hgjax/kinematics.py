"""Finger kinematics through MJX: forward kinematics, IK, and the points of each link.

The hand is fixed and the object never enters its kinematics, so one MJX model of the
hand serves every scene. Fingertip targets are reached by damped least squares on each
finger's 4-DOF chain (`mjx.kinematics` + `mjx.jac`), clamped to the joint limits; a
target left farther than `ik_tol` is out of reach.
"""

from __future__ import annotations

import contextlib
import io
from typing import NamedTuple

import jax
import jax.numpy as jnp

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints a line per missing optional backend
    from mujoco import mjx

from hgjax import scene

IK_ITERATIONS = 8
PITCH_WEIGHT = 0.02
"""Metres per radian of distal pitch error, when IK also holds the fingertip's axis."""
IK_DAMPING = 1e-3
"""λ of damped least squares (m): keeps the step finite near singular poses."""


class Hand(NamedTuple):
    """The MJX hand and the ids the rollout needs."""

    model: mjx.Model
    tip_site: jnp.ndarray  # (k,) int32
    link_body: jnp.ndarray  # (k, 3) int32: proximal, middle, distal
    lower: jnp.ndarray  # (nq,) rad
    upper: jnp.ndarray  # (nq,) rad


def make_hand() -> Hand:
    m = scene.hand_model()
    info = scene.hand_info(m)
    return Hand(
        model=mjx.put_model(m),
        tip_site=jnp.asarray(info.tip_site),
        link_body=jnp.asarray(info.link_body),
        lower=jnp.asarray(info.lower),
        upper=jnp.asarray(info.upper),
    )


def _data(hand: Hand, q: jnp.ndarray) -> mjx.Data:
    d = mjx.make_data(hand.model).replace(qpos=q.astype(hand.model.qpos0.dtype))
    # mjx.jac reads the motion dofs that com_pos computes, not kinematics alone.
    return mjx.com_pos(hand.model, mjx.kinematics(hand.model, d))


def fingertips(hand: Hand, q: jnp.ndarray) -> jnp.ndarray:
    """Fingertip positions (k, 3), m, at joint angles q (nq,)."""
    return _data(hand, q).site_xpos[hand.tip_site]


def link_points(hand: Hand, q: jnp.ndarray) -> jnp.ndarray:
    """Each finger's chain of joint centres and tip (k, 4, 3): MCP, PIP, DIP, tip."""
    d = _data(hand, q)
    return jnp.concatenate([d.xpos[hand.link_body], d.site_xpos[hand.tip_site][:, None]], axis=1)


def ik(
    hand: Hand, q0: jnp.ndarray, targets: jnp.ndarray, pitch=None
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Joint angles that put each fingertip on its target.

    Args:
      q0: starting joint angles (nq,), rad (warm start: the current pose).
      targets: fingertip targets (k, 3), m.
      pitch: optional (k,) target of each finger's distal flexion angle, MCP + PIP + DIP
        (rad; pi/2 points the fingertip straight at the other finger). The finger's
        redundant DoF then holds the fingertip's axis, as a poking finger does.

    Returns:
      q: (nq,) within the joint limits; err: (k,) remaining tip distance to target, m.
    """
    k = targets.shape[0]
    n = scene.DOFS_PER_FINGER

    def body(q, _):
        d = _data(hand, q)
        tips = d.site_xpos[hand.tip_site]
        dq = []
        for i in range(k):
            jacp, _ = mjx.jac(hand.model, d, tips[i], hand.link_body[i, 2])
            J = jacp[i * n : (i + 1) * n].T  # (3, n): this finger's dofs only
            e = targets[i] - tips[i]
            if pitch is not None:
                row = jnp.array([[0.0, 1.0, 1.0, 1.0]], J.dtype)
                J = jnp.concatenate([J, row * PITCH_WEIGHT])
                e = jnp.append(e, PITCH_WEIGHT * (pitch[i] - jnp.sum(q[i * n + 1 : (i + 1) * n])))
            A = J @ J.T + IK_DAMPING**2 * jnp.eye(J.shape[0], dtype=J.dtype)
            dq.append(J.T @ jnp.linalg.solve(A, e.astype(J.dtype)))
        # Limits in q's dtype: float64 limits would promote a float32 carry (x64 on).
        lower, upper = hand.lower.astype(q.dtype), hand.upper.astype(q.dtype)
        q = jnp.clip(q + jnp.concatenate(dq).astype(q.dtype), lower, upper)
        return q, None

    q, _ = jax.lax.scan(body, q0, None, length=IK_ITERATIONS)
    err = jnp.linalg.norm(fingertips(hand, q) - targets, axis=-1)
    return q, err
