"""The grasp-search control law (SPEC §1) as pure, jittable JAX.

k contacts, each with a location `x_i` (world frame, m) and an outward unit normal
`n_i`. Each finger pushes a unit force into the surface, `f_i = −n_i`. The law moves
every contact tangentially by a fixed distance so as to drive the net force
`f_n = Σ f_i` and the net moment `m_n = Σ (x_i − c) × f_i` (about the contacts'
centroid `c`) toward zero:

    δ_f,i = +β f_n   on a surface believed convex,  −β f_n  on one believed concave
    δ_m,i = γ (m_n × f_i)
    δ_i   = δ_f,i + N(δ_f,i) δ_m,i,     N(v) = I − v vᵀ / vᵀv   (I when v = 0)
    Δx_i  = s · P_i δ_i / |P_i δ_i|,     P_i = I − n_i n_iᵀ      (0 when |P_i δ_i| < ε)

with s the trial's step size.

Every function here works on one trial (no batch axis) in float32 or float64; batch
with `jax.vmap`. Nothing divides by a norm that can vanish, so degenerate input
(coincident contacts, zero net force, zero moment, opposed normals, normals that are
not quite unit) stays finite. `hgjax.reference.law` is the same law in plain NumPy.
"""

from __future__ import annotations

import jax.numpy as jnp

from hgjax.trial.params import ControllerParams


def safe_unit(v: jnp.ndarray, eps: float) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Unit vectors along the last axis and their norms; zero where the norm <= eps.

    Nothing divides by a norm that can vanish, and the gradient stays finite there."""
    norm = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    big = norm > eps
    unit = jnp.where(big, v / jnp.where(big, norm, 1.0), 0.0)
    return unit, norm[..., 0]


def unit_normals(n: jnp.ndarray, eps: float = 1e-9) -> jnp.ndarray:
    """Renormalise sensed normals (k, 3); a zero normal stays zero."""
    return safe_unit(n, eps)[0]


def net_wrench(x: jnp.ndarray, n: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Net force and moment of unit forces f_i = −n_i.

    Args:
      x: contact locations (k, 3), m.
      n: outward unit normals (k, 3).

    Returns:
      f_n: net force (3,); m_n: net moment about the contacts' centroid (3,), m.
    """
    f = -n
    c = jnp.mean(x, axis=0)
    return jnp.sum(f, axis=0), jnp.sum(jnp.cross(x - c, f), axis=0)


def is_done(x: jnp.ndarray, n: jnp.ndarray, params: ControllerParams) -> jnp.ndarray:
    """The done test: |f_n| < τ_f and |m_n| < τ_m (contact of every finger is the caller's)."""
    f_n, m_n = net_wrench(x, n)
    return (jnp.linalg.norm(f_n) < params.tau_f) & (jnp.linalg.norm(m_n) < params.tau_m)


def directions(
    x: jnp.ndarray, n: jnp.ndarray, concave: jnp.ndarray, params: ControllerParams
) -> jnp.ndarray:
    """The composed, tangent-projected descent directions δ_i before scaling (k, 3).

    Args:
      x: contact locations (k, 3), m.
      n: outward normals (k, 3), renormalised here.
      concave: per-contact belief that the surface is concave (k,), bool.
      params: `beta`, `gamma`, `eps` are used.
    """
    n = unit_normals(n, params.eps)
    f = -n
    f_n, m_n = net_wrench(x, n)
    sign = jnp.where(concave, -1.0, 1.0)[:, None]
    d_f = sign * params.beta * f_n[None, :]  # (k, 3)
    d_m = params.gamma * jnp.cross(m_n[None, :], f)  # (k, 3)
    # N(d_f) d_m: drop the part of the moment step that fights the force step.
    u_f, _ = safe_unit(d_f, params.eps)
    d_m = d_m - jnp.sum(u_f * d_m, axis=-1, keepdims=True) * u_f
    d = d_f + d_m
    return d - jnp.sum(n * d, axis=-1, keepdims=True) * n


def displacements(
    x: jnp.ndarray,
    n: jnp.ndarray,
    concave: jnp.ndarray,
    step_size: jnp.ndarray,
    params: ControllerParams,
) -> jnp.ndarray:
    """Tangential contact displacements Δx_i of the composed law (k, 3), m.

    Each has length `step_size` (m, the trial's), or is zero where the composed direction
    vanishes (below `params.eps`), e.g. at an antipodal grasp.
    """
    u, _ = safe_unit(directions(x, n, concave, params), params.eps)
    return step_size * u


def curvature_signal(
    x_prev: jnp.ndarray, n_prev: jnp.ndarray, x: jnp.ndarray, n: jnp.ndarray
) -> jnp.ndarray:
    """σ = Δfᵀ Δx from one finger's two latest touches (scalar, m); works on (..., 3).

    On a convex sphere of radius R a tangential step gives σ ≈ −|Δx|²/R; on a
    concave one, +|Δx|²/R; on a plane, 0.
    """
    return jnp.sum((n_prev - n) * (x - x_prev), axis=-1)  # Δf = −(n − n_prev)


def update_belief(
    concave: jnp.ndarray, sigma: jnp.ndarray, params: ControllerParams
) -> jnp.ndarray:
    """New concavity belief from σ: convex below −a1, concave above a2, else unchanged."""
    return jnp.where(sigma < -params.a1, False, jnp.where(sigma > params.a2, True, concave))
