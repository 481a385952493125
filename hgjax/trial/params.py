"""Parameters of the grasp-search controller, the probe and the time model.

One frozen dataclass, registered as a JAX pytree whose leaves are its numbers, so a
jitted function takes it as an ordinary argument and a sweep varies any of them as data,
on one compiled program. What differs between the trials of one batch is not here but in
each trial's inputs (`rollout.TrialInputs`): the controller (an index into the model's
controllers) and the step size. Both are data, so every controller and every step size
share one program and a batch holds every arm of a paired trial. A controller's own
parameters, if it has any, are its own (`laws.Controller.params`); it also reads these.
"""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Everything the control law, the state machine and the probe need that is the same
    for every trial of a batch.

    Lengths are metres, times seconds, angles radians unless the name says otherwise.
    """

    beta: float = 1.0
    """Force-law coefficient β (unitless): δ_f = ±β f_n."""
    gamma: float = 30.0
    """Moment-law coefficient γ (1/m): δ_m = γ m_n × f_i. γ/β ≈ 1/(object half-size)."""
    a1: float = 2.0e-5
    """Convex threshold on σ = Δfᵀ Δx (m): σ < −a1 means convex."""
    a2: float = 2.0e-5
    """Concave threshold on σ (m): σ > a2 means concave."""
    tau_f: float = 0.1
    """Done threshold on |f_n| (unit forces: 0.1 is about 6° of misalignment)."""
    tau_m: float = 0.005
    """Done threshold on |m_n| (m, unit forces): τ_f × a 50 mm grasp width, the same
    misalignment as τ_f seen as a moment."""
    eps: float = 1.0e-9
    """Below this norm a direction counts as zero (no move, no division)."""
    clearance: float = 0.002
    """Retract distance along the current normal before translating (m)."""
    approach_max: float = 0.015
    """Longest approach along −n before the contact counts as lost (m)."""
    speed: float = 0.01
    """Fingertip speed along every segment of a probe (m/s)."""
    dwell: float = 0.5
    """Time spent sensing at each touch (s)."""
    t_max: float = 400.0
    """Simulated time after which a trial times out (s)."""
    noise_rad: float = 0.0
    """Geometric sensing: standard deviation of Gaussian angular noise on each sensed
    normal (rad)."""
    force_noise: float = 0.0
    """Physics sensing: standard deviation of Gaussian noise on each force component a
    fingertip load cell reads (N)."""
    torque_noise: float = 0.0
    """Physics sensing: standard deviation of Gaussian noise on each torque component a
    fingertip load cell reads (N m)."""
    hold_squeeze: float = 1.0
    """Physics sensing: the force each finger presses along its sensed normal in the hold
    test after a done grasp (N); the search's own presses are the law's unit force."""
    ik_tol: float = 5.0e-4
    """A fingertip farther than this from its IK target is unreachable (m)."""
    link_margin: float = 0.001
    """Length at each link's tip end not tested against the object (m): the touching end."""
    recovery_attempts: float = 3.0
    """How many of the recovery heuristics (`RECOVERY_FACTORS`, in order) a finger tries
    after a failed probe before its contact counts as lost; a whole number, 0–3."""

    def replace(self, **changes) -> ControllerParams:
        return dataclasses.replace(self, **changes)


FIELDS = tuple(f.name for f in dataclasses.fields(ControllerParams))

jax.tree_util.register_dataclass(ControllerParams, data_fields=list(FIELDS), meta_fields=[])

RECOVERY_FACTORS = (0.5, 0.25, 0.0)
"""Recovery attempt a retries the failed displacement scaled by RECOVERY_FACTORS[a]:
half the step, a quarter of it, then 0 — a re-approach of the last good contact along
its normal. After `recovery_attempts` of them (all three by default; 0: none, a failed
probe loses the contact at once) the contact is lost for good."""
