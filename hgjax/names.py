"""The words of a run's table, one spelling each: how a trial ended, which controller ran,
which phase a finger was in.

Plain Python, no JAX: the trial keeps an `Outcome` as an int32, the table its `label`.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """How a trial ended. `label` is its value in the table's `outcome` column."""

    RUNNING = -1
    """Not ended yet: only a trial cut short (`rollout.trace` with too few probes)."""
    DONE = 0
    """Every finger in contact with |f_n| < τ_f and |m_n| < τ_m: the grasp is found."""
    TIMEOUT_EQUILIBRIUM = 1
    """Time ran out with the search settled at an equilibrium above the done thresholds
    (`rollout.SETTLED_STEPS`), e.g. both fingers on one corner."""
    TIMEOUT_CYCLING = 2
    """Time ran out with the search still wandering."""
    LOST_CONTACT = 3
    """A finger's recovery heuristics were exhausted: its contact is lost for good."""
    UNREACHABLE = 4
    """The first touch failed: the open hand met the object, or a fingertip met nothing
    or could not reach the surface it met."""
    NONFINITE = 5
    """The trial's state went non-finite; it is kept as it was before, never a success."""

    @property
    def label(self) -> str:
        return self.name.lower()


class Phase(enum.IntEnum):
    """A finger's phase in the state machine (`hgjax.trial.machine`), as the per-probe
    record's `phase` column holds it (records.parquet)."""

    CONVEX = 0
    CONCAVE = 1
    RECOVER = 2
    DONE = 3
    TIMEOUT = 4
    LOST = 5


OUTCOMES = tuple(o.label for o in Outcome if o is not Outcome.RUNNING)
"""Every value of the `outcome` column, indexed by code: `OUTCOMES[Outcome.DONE]`."""

OBJECTS = ("sphere", "cube", "concave_cube", "capped_cylinder")
"""The built-in objects, as the `object` column names them (`scenes.objects` builds each:
its `OBJECT_NAMES` are these). Here too so that a command can name them without
importing the mesh builders (trimesh)."""

CONVEX = "convex"
"""The convex-only controller: the classic law, the surface believed convex everywhere."""
SWITCHING = "switching"
"""The switching controller: the convex or the concave law per finger, chosen by its
curvature estimate."""
CONTROLLERS = (CONVEX, SWITCHING)
"""The built-in controllers, in the order tables and figures show them. The `controller`
column holds these, and anyone's own controller by its import path, `module:attribute`
(`hgjax.host.controllers`), shown after them."""
CONTROLLER_LABELS = {"convex": "convex-only", "switching": "switching"}
"""How figures and the report name each built-in controller."""


def controller_label(controller: str) -> str:
    """A controller's name in figures and the report: a built-in's label, an import
    path's attribute (`mylab.laws:hysteresis` is `hysteresis`), anything else as it is."""
    if controller in CONTROLLER_LABELS:
        return CONTROLLER_LABELS[controller]
    return controller.rpartition(":")[2] or controller
