"""The control law (SPEC §1): JAX against the NumPy reference, and descent by finite
differences on spheres and planes (SPEC §6)."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from conftest import assert_tree_close
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hgjax.reference import law
from hgjax.trial import controller
from hgjax.trial.params import ControllerParams

PARAMS = ControllerParams()
STEP = 0.004
"""A trial's step size (m): data of each trial, not a parameter."""
EPS_MACH = {np.float64: np.finfo(np.float64).eps, np.float32: np.finfo(np.float32).eps}


def _law(x, n, concave, step, x_prev, n_prev, belief, sigma, params):
    """Every public function of the law at once: one compile per (k, dtype)."""
    return dict(
        dx=controller.displacements(x, n, concave, step, params),
        wrench=controller.net_wrench(x, n),
        done=controller.is_done(x, n, params),
        sigma=controller.curvature_signal(x_prev, n_prev, x, n),
        belief=controller.update_belief(belief, sigma, params),
    )


LAW = jax.jit(_law)
DX = jax.jit(controller.displacements)
DX_BATCH = jax.jit(jax.vmap(controller.displacements, in_axes=(0, 0, 0, None, None)))
SIGMA = jax.jit(controller.curvature_signal)
BELIEF = jax.jit(controller.update_belief)


# --------------------------------------------------------------------------------------
# Random inputs, with the degenerate configurations as explicit kinds.


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def _array(shape, lo, hi):
    """Every element drawn (no fill value: constant arrays would all be degenerate)."""
    return arrays(np.float64, shape, elements=_floats(lo, hi), fill=st.nothing())


def _unit_rows(v):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > 1e-3, v / np.where(norm > 1e-3, norm, 1.0), [0.0, 0.0, 1.0])


def _balanced(u, v, k):
    """k unit vectors summing to zero (up to rounding): ±u for k = 2, a star for k = 3."""
    if k == 2:
        return np.stack([u, -u])
    w = _unit_rows(np.cross(u, v)[None])[0]
    if abs(w @ u) > 1e-6:  # v ∥ u: any perpendicular axis will do
        w = _unit_rows(np.cross(u, [u[1], u[2], u[0] + 1.0])[None])[0]
    b = np.cross(w, u)
    angles = 2 * np.pi * np.arange(k) / k
    return np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * b


KINDS = (
    "random",  # general position
    "coincident",  # every contact at one point: zero moment arm
    "opposed",  # n_1 = −n_0: zero net force for k = 2
    "equal",  # all normals equal
    "inline",  # equal normals, contacts on their common line of action: zero moment
    "balanced",  # normals summing to zero, contacts anywhere: moment only
    "antipodal",  # balanced normals, lines of action through one point: zero wrench
    "zero_normal",  # one sensed normal is the zero vector
)


@st.composite
def contact_sets(draw, k):
    """(kind, x (k, 3), n (k, 3)): locations within 0.05 m, normals scaled by 0.9–1.1."""
    kind = draw(st.sampled_from(KINDS))
    x = draw(_array((k, 3), -0.05, 0.05))
    u = _unit_rows(draw(_array((k, 3), -1.0, 1.0)))
    scale = draw(_array((k,), 0.9, 1.1))
    t = draw(_array((k,), -0.05, 0.05))
    if kind == "coincident":
        x = np.broadcast_to(x[0], x.shape).copy()
    elif kind == "opposed":
        u[1] = -u[0]
    elif kind == "equal":
        u = np.broadcast_to(u[0], u.shape).copy()
    elif kind == "inline":
        u = np.broadcast_to(u[0], u.shape).copy()
        x = x[0] + t[:, None] * u
    elif kind == "balanced":
        u = _balanced(u[0], u[1], k)
    elif kind == "antipodal":
        u = _balanced(u[0], u[1], k)
        x = x[0] + t[:, None] * u
    elif kind == "zero_normal":
        u[draw(st.integers(0, k - 1))] = 0.0
    return kind, x, u * scale[:, None]


@st.composite
def law_params(draw):
    """(params, step size): the law's numbers and a trial's step."""
    params = PARAMS.replace(
        beta=draw(_floats(0.1, 10.0)),
        gamma=draw(st.one_of(st.just(0.0), _floats(0.0, 100.0), _floats(1.0, 100.0))),
    )
    return params, draw(_floats(1e-4, 0.02))


def _sigmas(params):
    """σ values, the thresholds themselves and their float neighbours included."""
    edges = []
    for a in (params.a1, params.a2):
        for v in (a, -a):
            edges += [v, np.nextafter(v, np.inf), np.nextafter(v, -np.inf)]
    return st.one_of(st.sampled_from([0.0, *edges]), _floats(-1e-3, 1e-3))


# --------------------------------------------------------------------------------------
# Tolerances: what a correct float computation can differ by.


def _numpy_directions(x, n, concave, params):
    """The law's intermediate vectors in float64 NumPy, for error bounds only.

    Returns (x − c, unit normals, f_n, m_n, d_m, |d_f|, composed d before and after the
    tangent projection).
    """
    norm_n = np.linalg.norm(n, axis=-1, keepdims=True)
    u = np.where(norm_n > params.eps, n / np.where(norm_n > 0, norm_n, 1.0), 0.0)
    f = -u
    f_n = f.sum(0)
    arm = x - x.mean(0)
    m_n = np.cross(arm, f).sum(0)
    sign = np.where(concave, -1.0, 1.0)[:, None]
    d_f = sign * params.beta * f_n
    d_m = params.gamma * np.cross(m_n, f)
    norm_df = params.beta * np.linalg.norm(f_n)
    u_f = d_f / norm_df if norm_df > params.eps else np.zeros_like(d_f)
    d_raw = d_f + d_m - (u_f * d_m).sum(-1, keepdims=True) * u_f
    d = d_raw - (u * d_raw).sum(-1, keepdims=True) * u
    return arm, u, f_n, m_n, d_m, norm_df, d_raw, d


def _dx_tolerance(x, n, concave, params, step, eps_mach, base):
    """Per-contact tolerance on Δx (k,), np.inf where its direction is not determined.

    Δx_i = s δ_i/|δ_i| is as accurate as δ_i relative to |δ_i|: near a zero of δ_i (an
    equilibrium), or where δ_i is nearly normal and the projection cancels, the
    direction is rounding noise; at |δ_i| ≈ ε (or |δ_f| ≈ ε, where N switches) either
    answer is right. Elsewhere the tolerance is `base` plus a forward-error bound.
    """
    k = len(x)
    arm, _, _, m_n, d_m, norm_df, d_raw, d = _numpy_directions(x, n, concave, params)
    norm_d = np.linalg.norm(d, axis=-1)
    e = 16 * eps_mach
    err_df = params.beta * e * k
    err_dm = (
        params.gamma * e * (k * (np.abs(arm).sum() + k * np.abs(x).max()) + np.linalg.norm(m_n))
    )
    err_uf = err_df / norm_df if norm_df > params.eps else 0.0
    err_d = (
        err_df
        + err_dm
        + 2 * np.linalg.norm(d_m, axis=-1) * err_uf
        + e * np.linalg.norm(d_raw, axis=-1)  # the projection's cancellation
    )
    err_dx = step * 2 * err_d / np.maximum(norm_d, 1e-300)
    tol = base + 4 * err_dx
    undetermined = (
        (np.abs(norm_d - params.eps) <= 4 * err_d)
        | (abs(norm_df - params.eps) <= 4 * err_df)
        | ((err_dx > 0.05 * step) & (norm_d > params.eps))
    )
    return np.where(undetermined, np.inf, tol)


def _assert_finite(tree, name):
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        leaf = np.asarray(leaf)
        assert np.all(np.isfinite(leaf.astype(float))), f"{name}{jax.tree_util.keystr(path)}"


# --------------------------------------------------------------------------------------
# JAX == NumPy reference.

TOL = {
    # dtype: (Δx base tolerance relative to step size, wrench atol, σ atol)
    np.float64: (1e-12 / 0.004, 1e-13, 1e-14),
    np.float32: (1e-5, 2e-6, 2e-7),
}


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("k", [2, 3])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_law_matches_reference(k, dtype, data):
    kind, x, n = data.draw(contact_sets(k), label="contacts")
    concave = data.draw(arrays(np.bool_, (k,)), label="concave")
    params, step = data.draw(law_params(), label="params")
    _, x_prev, n_prev = data.draw(contact_sets(k), label="previous contacts")
    belief = data.draw(arrays(np.bool_, (k,)), label="belief")
    sigma = np.array([data.draw(_sigmas(params), label="sigma") for _ in range(k)])
    if dtype is np.float32:
        # The reference sees exactly the float32 numbers the JAX law sees.
        x, n, x_prev, n_prev, sigma = (a.astype(np.float32) for a in (x, n, x_prev, n_prev, sigma))
        params = params.replace(a1=float(np.float32(params.a1)), a2=float(np.float32(params.a2)))

    got = LAW(x, n, concave, step, x_prev, n_prev, belief, sigma, params)
    _assert_finite(got, f"law[{kind}]")
    for key in ("dx", "wrench", "sigma"):
        for leaf in jax.tree.leaves(got[key]):
            assert leaf.dtype == dtype, f"{key} computed in {leaf.dtype}, not {dtype}"

    x64, n64 = x.astype(float), n.astype(float)
    base_dx, tol_w, tol_s = TOL[dtype]
    ref_wrench = law.net_wrench(x64, n64)
    assert_tree_close(got["wrench"], ref_wrench, f"net_wrench[{kind}]", atol=tol_w)

    f_norm, m_norm = (np.linalg.norm(v) for v in ref_wrench)
    if abs(f_norm - params.tau_f) > 1e-5 and abs(m_norm - params.tau_m) > 1e-6:
        assert bool(got["done"]) == law.is_done(x64, n64, params), kind

    ref_sigma = [law.curvature_signal(x_prev[i], n_prev[i], x64[i], n64[i]) for i in range(k)]
    assert_tree_close(got["sigma"], np.array(ref_sigma), f"sigma[{kind}]", atol=tol_s)
    ref_belief = [law.update_belief(belief[i], float(sigma[i]), params) for i in range(k)]
    np.testing.assert_array_equal(got["belief"], ref_belief, err_msg=f"update_belief[{kind}]")

    dx = np.asarray(got["dx"], float)
    ref_dx = law.displacements(x64, n64, concave, step, params)
    tol = _dx_tolerance(x64, n64, concave, params, step, EPS_MACH[dtype], base_dx * step)
    for i in range(k):
        if np.isfinite(tol[i]):
            err = np.abs(dx[i] - ref_dx[i]).max()
            assert err <= tol[i], (
                f"displacements[{kind}] contact {i}: |diff| {err:.3e} > {tol[i]:.3e}\n"
                f"  jax {dx[i]}\n  ref {ref_dx[i]}"
            )
        else:  # direction is rounding noise: still a step of length s or none
            length = np.linalg.norm(dx[i])
            assert length == 0 or abs(length - step) < 1e-5 * step


DEGENERATE = {
    "coincident": (np.zeros((2, 3)), [[0, 0, 1.0], [0, 1.0, 0]]),
    "opposed": ([[0, 0, 0.01], [0, 0.003, -0.01]], [[0, 0, 1.0], [0, 0, -1.0]]),
    "antipodal": ([[0, 0, 0.01], [0, 0, -0.01]], [[0, 0, 1.0], [0, 0, -1.0]]),
    "equal": ([[0.01, 0, 0], [0, 0.01, 0]], [[1.0, 0, 0], [1.0, 0, 0]]),
    "equal_inline": ([[0.01, 0, 0], [0.03, 0, 0]], [[1.0, 0, 0], [1.0, 0, 0]]),
    "zero_normal": ([[0.01, 0, 0], [-0.01, 0, 0]], [[1.0, 0, 0], [0, 0, 0]]),
    "zero_normals": ([[0.01, 0, 0], [-0.01, 0, 0]], np.zeros((2, 3))),
    "all_zero": (np.zeros((2, 3)), np.zeros((2, 3))),
    "not_unit": ([[0.01, 0.002, 0], [-0.01, 0, 0.001]], [[1.1, 0, 0], [-0.9, 0.05, 0]]),
}


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("case", sorted(DEGENERATE))
@pytest.mark.parametrize("concave", [(False, False), (True, False), (True, True)])
def test_degenerate_inputs_stay_finite_and_match(case, concave, dtype):
    x, n = (np.asarray(a, dtype) for a in DEGENERATE[case])
    concave = np.array(concave)
    got = LAW(x, n, concave, STEP, x, n, concave, np.zeros(2, dtype), PARAMS)
    _assert_finite(got, case)
    dx = np.asarray(got["dx"], float)
    if dtype is np.float64:
        ref = law.displacements(x, n, concave, STEP, PARAMS)
        assert_tree_close(dx, ref, f"displacements[{case}]", atol=1e-12)
        assert_tree_close(got["wrench"], law.net_wrench(x, n), case, atol=1e-15)
    np.testing.assert_array_equal(got["sigma"], 0.0)
    lengths = np.linalg.norm(dx, axis=-1)
    assert np.all((lengths == 0) | (np.abs(lengths - STEP) < 1e-6)), lengths
    if case in ("antipodal", "zero_normals", "all_zero"):
        # No force, no moment: no move. (In float32 an antipodal pair still has no
        # rounding here: its numbers are exactly opposite.)
        np.testing.assert_array_equal(dx, 0.0)


# --------------------------------------------------------------------------------------
# Steps are tangent, of length s or zero; antipodal contacts stay.


@pytest.mark.parametrize("k", [2, 3])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_step_is_tangent_and_of_step_size(k, data):
    kind, x, n = data.draw(contact_sets(k), label="contacts")
    concave = data.draw(arrays(np.bool_, (k,)), label="concave")
    params, s = data.draw(law_params(), label="params")
    dx = np.asarray(DX(x, n, concave, s, params))
    assert np.all(np.isfinite(dx)), kind
    norm_n = np.linalg.norm(n, axis=-1, keepdims=True)
    unit = n / np.where(norm_n > 0, norm_n, 1.0)
    # One projection leaves a normal part of ~ε|δ before projection|, i.e. of
    # ~ε|δ_raw|/|δ| of the step: negligible unless δ_raw was almost normal.
    _, _, _, _, _, _, d_raw, d = _numpy_directions(x, n, concave, params)
    cond = np.linalg.norm(d_raw, axis=-1) / np.maximum(np.linalg.norm(d, axis=-1), params.eps)
    np.testing.assert_array_less(
        np.abs((dx * unit).sum(-1)), s * (1e-12 + 64 * EPS_MACH[np.float64] * cond)
    )
    lengths = np.linalg.norm(dx, axis=-1)
    assert np.all((lengths == 0) | (np.abs(lengths - s) < 1e-12 * s)), (kind, lengths, s)


@pytest.mark.parametrize("seed", range(5))
def test_antipodal_contacts_on_a_sphere_do_not_move(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        centre = rng.uniform(-0.02, 0.02, 3)
        radius = rng.uniform(0.01, 0.06)
        u = _unit_rows(rng.normal(size=(1, 3)))[0]
        x = np.stack([centre + radius * u, centre - radius * u])
        n = (x - centre) / radius
        for concave in ([False, False], [True, False], [True, True]):
            params = PARAMS.replace(gamma=float(rng.uniform(0, 100)))
            dx = np.asarray(DX(x, n, np.array(concave), STEP, params))
            np.testing.assert_array_equal(dx, 0.0, err_msg=f"{x=}, {n=}, {concave=}")


def test_antipodal_float32_needs_an_eps_above_rounding():
    """In float32 an antipodal pair of *computed* normals leaves |δ| at rounding level
    (~1e-7 γ), far above the default ε = 1e-9: the contacts then take a full step in
    a noise direction. An ε above float32 rounding restores the no-move rule."""
    rng = np.random.default_rng(0)
    moved = 0
    for _ in range(50):
        centre = rng.uniform(-0.02, 0.02, 3)
        radius = rng.uniform(0.01, 0.06)
        u = _unit_rows(rng.normal(size=(1, 3)))[0]
        x = np.stack([centre + radius * u, centre - radius * u]).astype(np.float32)
        n = (x - centre.astype(np.float32)) / np.float32(radius)
        no = np.array([False, False])
        moved += bool(np.any(np.asarray(DX(x, n, no, STEP, PARAMS)) != 0))
        np.testing.assert_array_equal(DX(x, n, no, STEP, PARAMS.replace(eps=1e-4)), 0.0)
    assert moved > 0  # the default ε does not filter float32 rounding


# --------------------------------------------------------------------------------------
# Descent by finite differences (SPEC §6), errors from the NumPy reference.

BATCH = 64
FD = 1e-7  # finite-difference move, m


def _e_f(x, n):
    f_n, _ = law.net_wrench(x, n)
    return 0.5 * float(f_n @ f_n)


def _e_m(x, n):
    _, m_n = law.net_wrench(x, n)
    return 0.5 * float(m_n @ m_n)


def _sphere_contacts(rng, k, inside):
    """BATCH random sets of k contacts on spheres; normals outward of the solid."""
    centre = rng.uniform(-0.02, 0.02, (BATCH, 1, 3))
    radius = rng.uniform(0.015, 0.06, (BATCH, 1, 1))
    u = rng.normal(size=(BATCH, k, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    x = centre + radius * u
    return centre, radius, x, (-u if inside else u)


def _on_sphere(x, centre, radius, inside):
    """Re-project a moved point onto the sphere and take the normal there."""
    u = (x - centre) / np.linalg.norm(x - centre)
    return centre + radius * u, (-u if inside else u)


def _force_fd(x, n, dx, centre, radius, inside, step):
    """e_f changes, moving each contact alone (k,) and all at once, by `FD` along Δx."""
    k = len(x)
    e0 = _e_f(x, n)
    moved_x, moved_n = x.copy(), n.copy()
    alone = np.zeros(k)
    for i in range(k):
        xi, ni = _on_sphere(x[i] + FD * dx[i] / step, centre, radius, inside)
        x1, n1 = x.copy(), n.copy()
        x1[i], n1[i] = xi, ni
        alone[i] = _e_f(x1, n1) - e0
        moved_x[i], moved_n[i] = xi, ni
    return alone, _e_f(moved_x, moved_n) - e0


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(
    "inside, concave, descends",
    [(False, False, True), (True, True, True), (True, False, False)],
    ids=["convex-law-outside", "concave-law-inside", "convex-law-inside-ascends"],
)
def test_force_law_by_finite_differences(inside, concave, descends, seed, k):
    """Convex law on a sphere seen from outside and concave law inside decrease e_f at
    the predicted rate |P_i f_n|/R; the convex law inside a sphere increases it."""
    rng = np.random.default_rng(1000 * k + seed)
    centre, radius, x, n = _sphere_contacts(rng, k, inside)
    params = PARAMS.replace(gamma=0.0, beta=float(rng.uniform(0.5, 2.0)))
    dx = np.asarray(DX_BATCH(x, n, np.full((BATCH, k), concave), STEP, params))
    checked = 0
    for b in range(BATCH):
        f_n, _ = law.net_wrench(x[b], n[b])
        alone, together = _force_fd(x[b], n[b], dx[b], centre[b, 0], radius[b, 0, 0], inside, STEP)
        rates = np.linalg.norm(f_n - (n[b] @ f_n)[:, None] * n[b], axis=-1)  # |P_i f_n|
        for i in range(k):
            tangential = rates[i]
            if tangential < 1e-2:
                continue  # first-order change too small to see past the second order
            expected = -tangential / radius[b, 0, 0] if descends else tangential / radius[b, 0, 0]
            slope = alone[i] / FD
            assert np.sign(slope) == np.sign(expected), (b, i, slope, expected)
            np.testing.assert_allclose(slope, expected, rtol=1e-2, err_msg=f"config {b}, {i}")
            checked += 1
        if rates.sum() > 1e-2:
            assert (together < 0) == descends, (b, together)
    assert checked > BATCH  # not vacuous


@pytest.mark.parametrize("seed", range(6))
def test_moment_law_on_parallel_planes_by_finite_differences(seed):
    """Contacts on two parallel planes (normals ∓e_x, f_n = 0, m_n ≠ 0): δ_m lowers e_m
    at the rate |m_n|, and a full step of size s lands exactly on ½(|m_n| − s)²."""
    rng = np.random.default_rng(seed)
    for _ in range(BATCH):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        width = rng.uniform(0.01, 0.04)
        local = np.array(
            [[-width, *rng.uniform(-0.03, 0.03, 2)], [width, *rng.uniform(-0.03, 0.03, 2)]]
        )
        e_x = q[:, 0]
        x = local @ q.T + rng.uniform(-0.02, 0.02, 3)
        n = np.stack([-e_x, e_x])
        params = PARAMS.replace(gamma=float(rng.uniform(1.0, 100.0)))
        step = float(rng.uniform(5e-4, 0.01))
        concave = rng.random(2) < 0.5
        f_n, m_n = law.net_wrench(x, n)
        assert np.linalg.norm(f_n) < 1e-15
        m = np.linalg.norm(m_n)
        if m < 1e-3:
            continue
        dx = np.asarray(DX(x, n, concave, step, params))
        e0 = _e_m(x, n)
        for i in range(2):
            np.testing.assert_allclose(dx[i] @ e_x, 0.0, atol=1e-15)  # stays on its plane
            x1 = x.copy()
            x1[i] += FD * dx[i] / step
            np.testing.assert_allclose((_e_m(x1, n) - e0) / FD, -m, rtol=1e-3)
            x1 = x.copy()
            x1[i] += dx[i]
            np.testing.assert_allclose(_e_m(x1, n), 0.5 * (m - step) ** 2, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(
            _e_m(x + dx, n), 0.5 * (m - 2 * step) ** 2, rtol=1e-9, atol=1e-15
        )


# --------------------------------------------------------------------------------------
# Curvature estimate from successive touches.


def _successive_touches(rng, radius, step, inside, count=BATCH):
    """Pairs of touches on a sphere, the second a tangential step from the first,
    re-projected onto the sphere."""
    centre = rng.uniform(-0.02, 0.02, (count, 3))
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    t = rng.normal(size=(count, 3))
    t -= (t * u).sum(-1, keepdims=True) * u
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    lengths = rng.uniform(*step, (count, 1))
    x0 = centre + radius * u
    x1 = x0 + lengths * t
    u1 = (x1 - centre) / np.linalg.norm(x1 - centre, axis=-1, keepdims=True)
    x1 = centre + radius * u1
    sign = -1.0 if inside else 1.0
    return x0, sign * u, x1, sign * u1


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(
    "inside, radius", [(False, 0.030), (True, 0.019)], ids=["convex-R30", "concave-R19"]
)
def test_curvature_estimate_on_spheres(inside, radius, seed):
    rng = np.random.default_rng(seed)
    x0, n0, x1, n1 = _successive_touches(rng, radius, (0.001, 0.004), inside)
    sigma = np.asarray(SIGMA(x0, n0, x1, n1))
    expected = (1.0 if inside else -1.0) * np.sum((x1 - x0) ** 2, -1) / radius
    np.testing.assert_allclose(sigma, expected, rtol=1e-9)
    for start in (False, True):
        belief = np.asarray(BELIEF(np.full(BATCH, start), sigma, PARAMS))
        np.testing.assert_array_equal(belief, inside)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(
    "inside, radius", [(False, 0.030), (True, 0.019)], ids=["convex-R30", "concave-R19"]
)
def test_too_small_a_step_keeps_the_belief(inside, radius, seed):
    rng = np.random.default_rng(seed)
    largest = 0.9 * np.sqrt(min(PARAMS.a1, PARAMS.a2) * radius)  # |σ| = |Δx|²/R < a
    x0, n0, x1, n1 = _successive_touches(rng, radius, (1e-5, largest), inside)
    sigma = np.asarray(SIGMA(x0, n0, x1, n1))
    assert np.all(np.abs(sigma) < min(PARAMS.a1, PARAMS.a2))
    for start in (False, True):
        belief = np.asarray(BELIEF(np.full(BATCH, start), sigma, PARAMS))
        np.testing.assert_array_equal(belief, start)


def test_plane_gives_no_curvature_signal():
    rng = np.random.default_rng(0)
    n = np.broadcast_to(_unit_rows(rng.normal(size=(1, 3))), (BATCH, 3))
    x0 = rng.uniform(-0.05, 0.05, (BATCH, 3))
    step = rng.normal(size=(BATCH, 3)) * 0.003
    x1 = x0 + step - (step * n).sum(-1, keepdims=True) * n
    np.testing.assert_allclose(SIGMA(x0, n, x1, n), 0.0, atol=1e-18)


# --------------------------------------------------------------------------------------
# No re-tracing.


def test_jitted_law_compiles_once():
    traces = []

    def law(x, n, concave, step, params):
        traces.append(None)
        return controller.displacements(x, n, concave, step, params)

    jitted = jax.jit(law)
    rng = np.random.default_rng(0)
    for step in (0.001, 0.004, 0.02):
        x = rng.uniform(-0.05, 0.05, (2, 3))
        n = _unit_rows(rng.normal(size=(2, 3)))
        params = PARAMS.replace(
            beta=float(rng.uniform(0.1, 5)),
            gamma=float(rng.uniform(0, 50)),
            eps=1e-8,
        )
        jitted(x, n, rng.random(2) < 0.5, step, params).block_until_ready()
    assert len(traces) == 1
    assert jitted._cache_size() == 1
