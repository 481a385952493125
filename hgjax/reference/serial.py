"""The serial reference: one trial after another in NumPy + MuJoCo C.

What a researcher would write by hand around MuJoCo: a controller of NumPy functions
(the built-ins' twins in `hgjax.reference.law`, or anyone's own of the same contract,
`hgjax.trial.laws.Controller`), the NumPy state machine of `hgjax.reference.law`,
`mj_kinematics`/`mj_comPos`/`mj_jac` for the fingers and `mj_ray` (with its `normal`
output) against the object's mesh geom. It follows the same probe, recovery and time
model as `hgjax.trial.rollout`, step for step, so the batched JAX rollout can be checked
against it and benchmarked beside it.
"""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import numpy as np

from hgjax.names import Outcome
from hgjax.reference import law
from hgjax.trial.kinematics import IK_DAMPING, IK_ITERATIONS, PITCH_WEIGHT
from hgjax.trial.laws import Controller, Sensed
from hgjax.trial.machine import Phase
from hgjax.trial.params import ControllerParams
from hgjax.trial.probe import TINY
from hgjax.trial.rollout import HISTORY, settled, spread
from hgjax.trial.sensing import noise_key, seed_words
from scenes.scene import (
    APPROACH_STAGES,
    DOFS_PER_FINGER,
    OBJECT_GROUP,
    Scene,
    dls_ik,
    hand_info,
    link_points,
    open_pose,
)

_GROUPS = np.array([g == OBJECT_GROUP for g in range(6)], np.uint8)


@dataclasses.dataclass
class SerialResult:
    outcome: Outcome
    time_s: float
    n_probes: int
    recoveries: int
    force_residual: float
    moment_residual: float
    x: np.ndarray  # (k, 3)
    n: np.ndarray  # (k, 3)
    contacts: list  # per probe: (k, 3) contacts, first touch first


class SerialHand:
    """MuJoCo C kinematics, IK and ray casts for one scene."""

    def __init__(self, scene: Scene):
        self.m = scene.model
        self.d = mujoco.MjData(self.m)
        self.info = hand_info(self.m)
        self.k = len(self.info.tip_site)
        self._geom = np.zeros(1, np.int32)
        self._normal = np.zeros(3)

    def set_pose(self, quat, pos):
        self.d.mocap_quat[0] = quat
        self.d.mocap_pos[0] = pos
        mujoco.mj_kinematics(self.m, self.d)

    def _kin(self, q):
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)

    def fingertips(self, q) -> np.ndarray:
        self._kin(q)
        return self.d.site_xpos[self.info.tip_site].copy()

    def link_points(self, q) -> np.ndarray:
        self._kin(q)
        return link_points(self.d, self.info)

    def ray(self, origin, direction, length):
        """(hit, dist, normal) of the segment origin + t·direction, 0 < t <= length."""
        if length <= 0 or np.dot(direction, direction) < 1e-20:
            return False, length, np.zeros(3)
        dist = mujoco.mj_ray(
            self.m,
            self.d,
            np.asarray(origin, float),
            np.asarray(direction, float),
            _GROUPS,
            1,
            -1,
            self._geom,
            self._normal,
        )
        if dist < 0 or dist <= 1e-9 or dist > length:
            return False, length, np.zeros(3)
        return True, dist, self._normal.copy()

    def ik(self, q0, targets, pitch=None):
        m, d, info = self.m, self.d, self.info
        q = dls_ik(m, d, info, q0, targets, IK_ITERATIONS, IK_DAMPING, pitch, PITCH_WEIGHT)
        return q, np.linalg.norm(self.fingertips(q) - targets, axis=1)

    def links_clear(self, q, params: ControllerParams) -> np.ndarray:
        pts = self.link_points(q)
        clear = np.ones(self.k, bool)
        for i in range(self.k):
            for j in range(3):
                seg = pts[i, j + 1] - pts[i, j]
                length = np.linalg.norm(seg)
                if j == 2:
                    length = max(length - params.link_margin, 0.0)
                if length > 1e-12 and self.ray(pts[i, j], seg / np.linalg.norm(seg), length)[0]:
                    clear[i] = False
        return clear

    def reach(self, q, targets, want, params):
        q_new, err = self.ik(q, targets)
        ok = want & (err < params.ik_tol)
        keep = np.repeat(ok, DOFS_PER_FINGER)
        q_new = np.where(keep, q_new, q)
        ok = ok & self.links_clear(q_new, params)
        return ok, np.where(np.repeat(ok, DOFS_PER_FINGER), q_new, q)


def _unit(v):
    return law.unit(v, TINY)


def _sense(key, n, params: ControllerParams):
    """The rollout's sensing noise, drawn from the same JAX stream (no noise: n itself)."""
    if params.noise_rad == 0.0:
        return np.array([law.unit(v, params.eps)[0] for v in n])
    noise = np.asarray(
        jax.random.normal(key, n.shape, np.float32 if n.dtype == np.float32 else None)
    )
    return np.array([law.unit(v, params.eps)[0] for v in n + params.noise_rad * noise])


def _elapsed(path, move, params):
    times = [p / params.speed + params.dwell for p, m in zip(path, move, strict=True) if m]
    return max(times + [0.0])


def first_touch(hand: SerialHand, params: ControllerParams):
    q0 = open_pose().copy()
    start = hand.fingertips(q0)
    x = start.copy()
    n = np.zeros((hand.k, 3))
    met = np.zeros(hand.k, bool)
    path = np.zeros(hand.k)
    for i in range(hand.k):
        direction, length = _unit(start[i] * np.array([-1.0, 0.0, 0.0]))
        met[i], path[i], n[i] = hand.ray(start[i], direction, length)
        if met[i]:
            x[i] = start[i] + path[i] * direction
    q = q0
    for j in range(1, APPROACH_STAGES + 1):
        q, _ = hand.ik(q, start + (j / APPROACH_STAGES) * (x - start), np.pi / 2)
    ok, q = hand.reach(q, x, met, params)
    clear = bool(np.all(hand.links_clear(q0, params)))
    return ok, x, n, q, path, clear


def simulate(
    scene: Scene,
    quat,
    pos,
    step_size: float,
    controller: Controller | str,
    seed: int,
    params: ControllerParams,
    hand: SerialHand | None = None,
) -> SerialResult:
    """One trial, exactly as `hgjax.trial.rollout.simulate` runs it, in NumPy + MuJoCo C.

    Args:
      controller: a `Controller` whose functions take and return NumPy arrays (the twin
        of a JAX one), or the name of a built-in (`law.TWINS`). Its `update` gets a
        `Sensed` of NumPy arrays and `params` as the run's `ControllerParams`.
    """
    if isinstance(controller, str):
        controller = law.TWINS[controller]
    hand = hand or SerialHand(scene)
    hand.set_pose(np.asarray(quat, float), np.asarray(pos, float))
    k = hand.k
    ok, x, n_true, q, path, clear = first_touch(hand, params)
    # The rollout's noise stream, drawn only when there is noise (no device work otherwise).
    key = sub = None
    if params.noise_rad:
        key, sub = jax.random.split(noise_key(seed_words(seed)))
    n = _sense(sub, n_true, params)
    fingers = [law.Finger() for _ in range(k)]
    one = controller.init(controller.params)
    states = jax.tree.map(lambda a: np.stack([np.asarray(a)] * k), one)
    x_prev, n_prev = x, n
    t = _elapsed(path, [True] * k, params)
    contacts = [x.copy()]
    history = [x.copy()] * HISTORY
    probes = recoveries = 0
    if not (clear and ok.all()):
        outcome = Outcome.UNREACHABLE
    elif law.is_done(x, n, params):
        outcome = Outcome.DONE
    else:
        outcome = Outcome.RUNNING
    while outcome == Outcome.RUNNING:
        in_law = np.array([f.phase in (Phase.CONVEX, Phase.CONCAVE) for f in fingers])
        phase = np.array([int(f.phase) for f in fingers], np.int32)
        sensed = Sensed(x, n, x_prev, n_prev, in_law, phase, probes, step_size, params)
        plan, states = controller.update(sensed, states, controller.params)
        dx = np.array([f.command(plan[i]) for i, f in enumerate(fingers)])
        move = np.array([f.phase <= Phase.RECOVER for f in fingers])
        touched = np.zeros(k, bool)
        x_new, n_new, path = x.copy(), n.copy(), np.zeros(k)
        for i in range(k):
            if not move[i]:
                continue
            start = x[i] + params.clearance * n[i]
            t_dir, t_len = _unit(dx[i])
            b_hit, b_dist, b_normal = hand.ray(start, t_dir, t_len)
            a_hit, a_dist, a_normal = hand.ray(start + dx[i], -n[i], params.approach_max)
            depth = params.clearance + t_len
            low = start + dx[i] - depth * n[i]
            w_hit, w_dist, w_normal = hand.ray(low, -t_dir, t_len + params.clearance)
            touched[i] = b_hit or a_hit or w_hit
            if b_hit:
                x_new[i], n_new[i] = start + b_dist * t_dir, b_normal
                path[i] = params.clearance + b_dist
            elif a_hit:
                x_new[i], n_new[i] = start + dx[i] - a_dist * n[i], a_normal
                path[i] = params.clearance + t_len + a_dist
            else:  # wrap round an edge (or nothing: w_dist is then the whole way back)
                x_new[i], n_new[i] = low - w_dist * t_dir, w_normal
                path[i] = params.clearance + t_len + 2 * params.approach_max - depth + w_dist
        target = np.where(touched[:, None], x_new, x)
        ok, q = hand.reach(q, target, touched, params)
        if key is not None:
            key, sub = jax.random.split(key)
        sensed = _sense(sub, n_new, params)
        n_next = np.where(ok[:, None], sensed, n)
        x_next = np.where(ok[:, None], x_new, x)
        for i, f in enumerate(fingers):
            if move[i]:
                f.transition(bool(ok[i]), dx[i], params)
        recoveries += int(np.sum(move & ~ok))
        x_prev, n_prev = x, n
        x, n = x_next, n_next
        t += _elapsed(path, move, params)
        probes += 1
        history[(probes - 1) % HISTORY] = x.copy()
        contacts.append(x.copy())
        in_contact = all(f.phase in (Phase.CONVEX, Phase.CONCAVE) for f in fingers)
        if in_contact and law.is_done(x, n, params):
            outcome = Outcome.DONE
        elif any(f.phase == Phase.LOST for f in fingers):
            outcome = Outcome.LOST_CONTACT
        elif t >= params.t_max:
            spread_steps = float(spread(np.array(history))) / step_size
            settle = settled(spread_steps)
            outcome = Outcome.TIMEOUT_EQUILIBRIUM if settle else Outcome.TIMEOUT_CYCLING
    f_n, m_n = law.net_wrench(x, n)
    return SerialResult(
        outcome,
        t,
        probes,
        recoveries,
        float(np.linalg.norm(f_n)),
        float(np.linalg.norm(m_n)),
        x,
        n,
        contacts,
    )
