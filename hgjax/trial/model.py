"""The model: what a compiled trial program reads besides its parameters and the trials.

As MJX's `step(m, d)` reads `m.opt`, every function of a trial takes the model first:
the hand, the stack of every object a batch may hold, and how casts are made. The last
is static (part of the program: another value is another compile, which the jit cache
sees); the rest are arrays.
"""

from __future__ import annotations

import dataclasses

import jax

from hgjax.trial.geometry import Triangles
from hgjax.trial.kinematics import Hand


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


jax.tree_util.register_dataclass(Model, data_fields=["hand", "objects"], meta_fields=["clustered"])
