"""Parameters of the grasp-search controller, the probe and the time model.

One frozen dataclass, registered as a JAX pytree whose leaves are the numbers, so a
jitted function takes it as an ordinary argument and a sweep can vary any number
(the step size above all) as data without a recompile. The one structural switch,
`switching`, is static: it decides at trace time whether the `CONCAVE` law exists.
"""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Everything the control law, the state machine and the probe need.

    Lengths are metres, times seconds, angles radians unless the name says otherwise.
    """

    step_size: float = 0.004
    """Fixed contact displacement per probe, s (m). Large values oscillate: keep it fixed."""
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
    """Standard deviation of Gaussian angular noise on each sensed normal (rad)."""
    ik_tol: float = 5.0e-4
    """A fingertip farther than this from its IK target is unreachable (m)."""
    link_margin: float = 0.001
    """Length at each link's tip end not tested against the object (m): the touching end."""
    recovery_attempts: float = 3.0
    """How many of the recovery heuristics (`machine.RECOVERY_FACTORS`, in order) a finger
    tries after a failed probe before its contact counts as lost; a whole number, 0–3."""
    switching: bool = dataclasses.field(default=True, metadata=dict(static=True))
    """Static: the switching controller (True) or the convex-only one (False)."""

    def replace(self, **changes) -> ControllerParams:
        return dataclasses.replace(self, **changes)


NUMERIC_FIELDS = tuple(
    f.name for f in dataclasses.fields(ControllerParams) if f.name != "switching"
)

jax.tree_util.register_dataclass(
    ControllerParams, data_fields=list(NUMERIC_FIELDS), meta_fields=["switching"]
)
