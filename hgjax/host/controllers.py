"""The controllers a sweep names: the built-ins by name, anyone's own by import path.

    controllers = ["convex", "switching", "mylab.laws:hysteresis"]

A name with a colon is `module:attribute`. The module is imported with the sweep file's
folder and the working directory on the import path, and the attribute must be a
`hgjax.Controller` whose functions run on a trial's inputs: `check` traces them once,
abstractly (`jax.eval_shape`, no compile), so a law that cannot run is refused before a
run starts rather than deep inside its compile. Every refusal is one `UserError` line.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

from hgjax.errors import UserError
from hgjax.names import CONTROLLERS
from hgjax.trial import laws
from hgjax.trial.laws import Controller
from hgjax.trial.params import ControllerParams

BUILTIN = dict(zip(CONTROLLERS, laws.BUILTINS, strict=True))
"""The built-in controllers by name."""
FINGERS = 2
"""Fingers of the trial `check` runs a controller's functions on."""


def is_import_path(name: str) -> bool:
    """Whether a controller name is an import path (`module:attribute`), not a built-in."""
    return ":" in name


def resolve(name: str, base_dir: str | os.PathLike | None = None) -> Controller:
    """The controller a sweep's name means: a built-in, or the object an import path names.

    Args:
      name: `convex`, `switching`, or `module:attribute` (the attribute may be dotted).
      base_dir: a folder put on the import path first (the sweep file's).

    Raises:
      UserError: the name is neither; the module does not import; it has no such
        attribute; the object is not a `Controller`; or its functions fail on a trial's
        inputs (`check`).
    """
    if name in BUILTIN:
        return BUILTIN[name]
    module_name, _, attribute = name.partition(":")
    if not (is_import_path(name) and module_name and attribute):
        raise UserError(
            f"{name!r} is neither a built-in controller ({', '.join(CONTROLLERS)}) nor an "
            "import path 'module:attribute'"
        )
    with _on_import_path(base_dir):
        try:
            obj = importlib.import_module(module_name)
        except Exception as err:  # the user's module may raise anything while importing
            raise UserError(f"{name!r}: cannot import {module_name!r} ({_why(err)})") from None
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise UserError(f"{name!r}: module {module_name!r} has no attribute {attribute!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, Controller):
        hint = "; call it in your module and name the result" if callable(obj) else ""
        raise UserError(
            f"{name!r} is an object of type {type(obj).__name__}, not a hgjax.Controller"
            f" (Controller(init, update, params)){hint}"
        )
    check(obj, name)
    return obj


def check(law: Controller, name: str = "controller") -> None:
    """Refuse a controller whose functions cannot run a trial, with one line.

    Traces `init` and `update` (and `concave`) on the abstract inputs of a trial of
    `FINGERS` fingers in float32: `update` must return displacements (k, 3) and a state
    of the structure and shapes `init` gave.
    """
    for field in ("init", "update"):
        if not callable(getattr(law, field)):
            raise UserError(f"{name!r}: its {field} is not a function")
    if law.concave is not None and not callable(law.concave):
        raise UserError(f"{name!r}: its concave is neither None nor a function")
    k = FINGERS
    vec = jax.ShapeDtypeStruct((k, 3), jnp.float32)
    sensed = laws.Sensed(
        x=vec,
        n=vec,
        x_prev=vec,
        n_prev=vec,
        touched=jax.ShapeDtypeStruct((k,), jnp.bool_),
        phase=jax.ShapeDtypeStruct((k,), jnp.int32),
        probes=jax.ShapeDtypeStruct((), jnp.int32),
        step_size=jax.ShapeDtypeStruct((), jnp.float32),
        settings=ControllerParams(),
    )
    try:
        states = jax.eval_shape(lambda p: laws.finger_states(law, p, k), law.params)
    except Exception as err:
        raise UserError(f"{name!r}: init(params) fails ({_why(err)})") from None
    try:
        out = jax.eval_shape(law.update, sensed, states, law.params)
    except Exception as err:
        raise UserError(f"{name!r}: update(sensed, state, params) fails ({_why(err)})") from None
    if not (isinstance(out, tuple) and len(out) == 2):
        raise UserError(f"{name!r}: update must return (displacements, state)")
    dx, new = out
    if getattr(dx, "shape", None) != (k, 3):
        got = getattr(dx, "shape", type(dx).__name__)
        raise UserError(f"{name!r}: update's displacements must have shape (k, 3), got {got}")
    same = jax.tree.structure(new) == jax.tree.structure(states)
    if not same or any(
        a.shape != b.shape
        for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(states), strict=True)
    ):
        raise UserError(
            f"{name!r}: update's state must keep the structure and shapes of init's, one per "
            f"finger: {_shapes(states)} from init, {_shapes(new)} from update"
        )
    if law.concave is not None:
        try:
            flag = jax.eval_shape(law.concave, new)
        except Exception as err:
            raise UserError(f"{name!r}: concave(state) fails ({_why(err)})") from None
        if getattr(flag, "shape", None) not in ((), (k,)):
            got = getattr(flag, "shape", type(flag).__name__)
            raise UserError(f"{name!r}: concave(state) must give one flag per finger, got {got}")


def _shapes(tree) -> str:
    return str(jax.tree.map(lambda a: tuple(a.shape), tree))


def _why(err: Exception) -> str:
    """An exception as a short phrase: its type and the first line of its message."""
    lines = str(err).strip().splitlines()
    text = f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."


@contextlib.contextmanager
def _on_import_path(base_dir):
    """`base_dir` and the working directory first on `sys.path` while importing."""
    added = [str(Path(p).resolve()) for p in (base_dir, os.getcwd()) if p is not None]
    added = [p for p in dict.fromkeys(added) if p not in sys.path]
    sys.path[:0] = added
    try:
        yield
    finally:
        for p in added:
            with contextlib.suppress(ValueError):
                sys.path.remove(p)
