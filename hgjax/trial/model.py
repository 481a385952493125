"""The model: what a compiled trial program reads besides its parameters and the trials.

As MJX's `step(m, d)` reads `m.opt`, every function of a trial takes the model first:
the hand, the stack of every object a batch may hold, how casts are made, and the
controllers a batch may run. How casts are made and the controllers' functions are
static (part of the program: another value is another compile, which the jit cache
sees); the rest, the controllers' parameters included, are arrays.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import jax

from hgjax.trial.geometry import Triangles
from hgjax.trial.kinematics import Hand
from hgjax.trial.laws import BUILTINS, Controller

if TYPE_CHECKING:  # physics imports probe, which imports this module
    from hgjax.trial.physics import Physics


SENSINGS = ("geometric", "physics")


@dataclasses.dataclass(frozen=True)
class Model:
    hand: Hand
    """The MJX hand and the ids a trial needs (`kinematics.make_hand`)."""
    objects: Triangles
    """Every object a batch may hold, padded to one triangle count and stacked
    (`scenes.triangles.stack`): arrays (O, T, ...); a trial picks its own by index."""
    clustered: bool = True
    """Static: casts go through the clusters of triangles, else every ray tests every
    triangle (`geometry.cast`). The same answers at a different cost, chosen on the host
    per device (`hgjax.host.program.clustered`)."""
    controllers: tuple[Controller, ...] = BUILTINS
    """Static: the controllers a batch may run, without their parameters (`with_controllers`);
    a trial picks its own by index (`rollout.TrialInputs.controller`)."""
    controller_params: tuple[Any, ...] = tuple(c.params for c in BUILTINS)
    """Each controller's parameters (pytrees), in the order of `controllers`."""
    sensing: str = "geometric"
    """Static: how a touch is found: "geometric" (ray casts against the true mesh,
    `probe`) or "physics" (MJX dynamics and the fingertips' load cells, `physics`)."""
    physics: Physics | None = None
    """The servoed hand and the object's convex pieces (`physics.make_physics`); needed
    by physics sensing only, which still reads `objects` for its links' test."""

    def __post_init__(self):
        if self.sensing not in SENSINGS:
            raise ValueError(f"sensing must be one of {SENSINGS}, not {self.sensing!r}")

    def with_controllers(self, controllers) -> Model:
        """The model running `controllers` (`laws.Controller`s): their functions in the
        program, their parameters as data."""
        controllers = tuple(controllers)
        return dataclasses.replace(
            self,
            controllers=tuple(c._replace(params=None) for c in controllers),
            controller_params=tuple(c.params for c in controllers),
        )


jax.tree_util.register_dataclass(
    Model,
    data_fields=["hand", "objects", "controller_params", "physics"],
    meta_fields=["clustered", "controllers", "sensing"],
)
