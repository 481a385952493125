"""The control law and state machine again, in plain loop-based NumPy.

Written straight from SPEC §1–§2, sharing no code with `hgjax.trial.controller` or
`hgjax.trial.machine`, so that the tests compare two independent readings of the
equations. The serial CPU baseline (`hgjax.reference.serial`) runs on it.

The two controllers are `Controller`s of NumPy functions (`convex`, `switching`): the
same contract as the JAX ones (`hgjax.trial.laws`), so a controller of anyone's own can
have a plain twin of this kind too, and `serial.simulate` runs either.
"""

from __future__ import annotations

import numpy as np

from hgjax.trial.laws import Controller, Sensed
from hgjax.trial.machine import Phase
from hgjax.trial.params import RECOVERY_FACTORS, ControllerParams


def _norm(v) -> float:
    return float(np.sqrt(sum(float(c) * float(c) for c in v)))


def unit(v, eps: float) -> tuple[np.ndarray, float]:
    """v / |v| and |v|; the zero vector where |v| <= eps."""
    n = _norm(v)
    return (np.asarray(v, float) / n if n > eps else np.zeros(3)), n


def net_wrench(x, n):
    """(f_n, m_n) for unit forces f_i = −n_i, moment about the contacts' centroid."""
    x = np.asarray(x, float)
    n = np.asarray(n, float)
    k = len(x)
    c = sum(x[i] for i in range(k)) / k
    f_n = np.zeros(3)
    m_n = np.zeros(3)
    for i in range(k):
        f_i = -n[i]
        f_n += f_i
        m_n += np.cross(x[i] - c, f_i)
    return f_n, m_n


def is_done(x, n, params: ControllerParams) -> bool:
    f_n, m_n = net_wrench(x, n)
    return _norm(f_n) < params.tau_f and _norm(m_n) < params.tau_m


def displacements(x, n, concave, step_size: float, params: ControllerParams) -> np.ndarray:
    """Δx (k, 3) of length `step_size`: one contact at a time, exactly as SPEC §1 writes it."""
    x = np.asarray(x, float)
    n = np.array([unit(v, params.eps)[0] for v in np.asarray(n, float)])
    f_n, m_n = net_wrench(x, n)
    out = np.zeros_like(x)
    for i in range(len(x)):
        f_i = -n[i]
        sign = -1.0 if concave[i] else 1.0
        d_f = sign * params.beta * f_n
        d_m = params.gamma * np.cross(m_n, f_i)
        vv = float(d_f @ d_f)
        N = np.eye(3) - np.outer(d_f, d_f) / vv if _norm(d_f) > params.eps else np.eye(3)
        d = d_f + N @ d_m
        P = np.eye(3) - np.outer(n[i], n[i])
        d = P @ d
        if _norm(d) > params.eps:
            out[i] = step_size * d / _norm(d)
    return out


def curvature_signal(x_prev, n_prev, x, n) -> float:
    """σ = Δfᵀ Δx with f = −n."""
    df = -(np.asarray(n, float) - np.asarray(n_prev, float))
    dx = np.asarray(x, float) - np.asarray(x_prev, float)
    return float(df @ dx)


def update_belief(concave: bool, sigma: float, params: ControllerParams) -> bool:
    if sigma < -params.a1:
        return False
    if sigma > params.a2:
        return True
    return bool(concave)


def _believe_convex(params) -> np.bool_:
    return np.bool_(False)


def _believed(concave):
    return concave


def _convex_update(sensed: Sensed, concave, params):
    return displacements(sensed.x, sensed.n, concave, sensed.step_size, sensed.settings), concave


def _switching_update(sensed: Sensed, concave, params):
    """Each finger in contact learns from σ of its latest touch against the one before."""
    learned = []
    for i, belief in enumerate(concave):
        if sensed.touched[i]:
            sigma = curvature_signal(sensed.x_prev[i], sensed.n_prev[i], sensed.x[i], sensed.n[i])
            belief = update_belief(belief, sigma, sensed.settings)
        learned.append(bool(belief))
    concave = np.array(learned)
    return displacements(sensed.x, sensed.n, concave, sensed.step_size, sensed.settings), concave


convex = Controller(init=_believe_convex, update=_convex_update, concave=_believed)
"""The convex-only controller, in NumPy."""
switching = Controller(init=_believe_convex, update=_switching_update, concave=_believed)
"""The switching controller, in NumPy."""
TWINS = {"convex": convex, "switching": switching}
"""The built-in controllers' NumPy twins, by name."""


class Finger:
    """One finger's state-machine state, mutable, for the serial loop."""

    def __init__(self):
        self.phase = Phase.CONVEX
        self.attempt = 0
        self.pending = np.zeros(3)

    def command(self, dx_law) -> np.ndarray:
        if self.phase in (Phase.CONVEX, Phase.CONCAVE):
            return np.asarray(dx_law, float)
        if self.phase == Phase.RECOVER:
            return RECOVERY_FACTORS[self.attempt] * self.pending
        return np.zeros(3)

    def transition(self, touched: bool, moved, params):
        """After a probe: `touched` the surface, having moved `moved`."""
        if self.phase in (Phase.CONVEX, Phase.CONCAVE):
            if touched:
                self.attempt = 0
            else:
                self.phase = Phase.RECOVER if params.recovery_attempts > 0 else Phase.LOST
                self.attempt = 0
                self.pending = np.asarray(moved, float).copy()
        elif self.phase == Phase.RECOVER:
            if touched:
                self.phase = Phase.CONVEX
                self.attempt = 0
                self.pending = np.zeros(3)
            else:
                self.attempt += 1
                if self.attempt >= min(params.recovery_attempts, len(RECOVERY_FACTORS)):
                    self.phase = Phase.LOST
