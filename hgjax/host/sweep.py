"""Sweep files: a whole study written as data, checked, then expanded to one row per trial.

A sweep is a TOML file (full reference with examples: `sweeps/README.md`)::

    name = "quick"                # optional; default: the file's stem
    seed = 0                      # sweep seed, integer >= 0; default 0

    [defaults]                    # factors every [[experiment]] inherits; each key optional
    trials = 20                   # trials per cell, integer >= 1
    controllers = ["convex", "switching"]  # and your own by import path: "mylab.laws:hysteresis"
    step_sizes_mm = [1, 2, 4]     # positive numbers
    orientations_deg = [0, 15, 30, 45, 60, 75, 90]  # or {start = 0, stop = 90, step = 15}
    perturb_deg = 5.0             # half-width of the uniform perturbation about y, in [0, 180]
    scales = [1.0]                # positive size factors
    pose = "orientation"          # "orientation" or "random"
    position_sd_mm = 3.0          # pose = "random" only: position ~ Normal(0, sd) per axis

    [controller]                  # overrides of ControllerParams numbers (not step_size, noise_rad)
    tau_f = 0.1

    [sensing]                     # or the mode alone: sensing = "physics"
    mode = "geometric"            # "geometric" (ray casts on the true mesh) or "physics" (MJX)
    noise_deg = 0.0               # geometric only: std of the angular noise on sensed normals
    coacd_threshold = 0.05        # physics only: the object's convex pieces
    force_noise_n = 0.0           # physics only: std of the load cells' noise per force axis
    torque_noise_nmm = 0.0        # physics only: the same per torque axis, N mm
    hold_squeeze_n = 1.0          # physics only: the hold test's squeeze per finger, N

    [run]
    chunk_size = 4096             # trials per batched chunk, integer >= 1 (default: by device)
    record = 0                    # trials per experiment that keep their whole per-probe record

    [[experiment]]                # one or more
    id = "concave_cube"           # required, unique, [a-z0-9_]+
    objects = ["concave_cube"]    # required: built-in names or mesh paths (relative to this file)
    orientations_deg = [0, 45]    # any [defaults] key may be overridden here
    sensing = {mode = "physics", force_noise_n = 0.01}  # or "physics"; inherits [sensing]

Rules. Every key is known: an unknown key or section is refused with a did-you-mean. Numbers
are finite; booleans are not integers; factor lists are non-empty and free of duplicates,
except `orientations_deg = []`, which means "no orientation factor" (the pose is then the
perturbation alone). An orientation range includes its stop; it needs step > 0 and
stop >= start, and every orientation lies in [-360, 360]. Built-in objects are `sphere`,
`cube`, `concave_cube` and `capped_cylinder`; any other name is a mesh path that must exist
(meshes are not loaded here). A controller is `convex`, `switching`, or one of anyone's own
named `module:attribute`: it is imported here, with the sweep file's folder on the import
path, and must be a `hgjax.Controller` that runs (`hgjax.host.controllers`).
`orientations_deg`/`perturb_deg` do not apply to a random pose and `position_sd_mm`
applies only to one: written in an [[experiment]] where they do not apply, they are
refused; inherited from [defaults], they are dropped. So are the [sensing] keys of the
other mode (`noise_deg` is geometric's; `coacd_threshold` and the load-cell noise are
physics'). Every refusal is a `UserError` of one line naming the
file and the field.

Cells and trials. An experiment's cells are objects × scales × controllers × step sizes ×
orientations (one when there is no orientation factor), each run `trials` times. `expand`
lists them in the order experiment, object, scale, controller, step size, orientation,
trial: the scene (object, scale), which may need its own compiled model, changes least
often, so a runner can cut the rows into chunks in order.

Randomness. A trial's pose comes from a numpy Generator seeded by SHA-256 of its identity
(sweep seed, experiment, object label, scale, step size, orientation, trial index). The
controller is deliberately left out, so both controllers meet the same poses (a paired
design); the `seed` column (for sensing noise) hashes the identity plus the controller.
Neither depends on row order, so reordering, chunking or adding experiments never changes
a trial.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from hgjax.errors import UserError
from hgjax.host import controllers as laws
from hgjax.names import CONTROLLERS
from hgjax.trial.params import FIELDS, RECOVERY_FACTORS, ControllerParams
from scenes.decompose import Coacd
from scenes.objects import OBJECT_NAMES, canonical_spec, object_label, parse_builtin

POSES = ("orientation", "random")
SENSING = ("geometric", "physics")
"""How a touch is found (SPEC §3): a ray cast against the true mesh, or MJX dynamics on
the object's convex pieces with the contact read from the fingertips' load cells."""
MAX_ORIENTATIONS = 10_000
"""Most orientation values one range may produce (guards against step = 1e-9)."""

COLUMNS = (
    "experiment", "object", "object_spec", "scale", "controller", "step_size_mm",
    "orientation_deg", "perturb_deg", "trial", "seed", "pos_x", "pos_y", "pos_z",
    "quat_w", "quat_x", "quat_y", "quat_z", "trial_id",
)  # fmt: skip

_TOP_KEYS = ("name", "seed", "defaults", "controller", "sensing", "run", "experiment")
_FACTOR_DEFAULTS: dict[str, Any] = {
    "trials": 20,
    "controllers": CONTROLLERS,
    "step_sizes_mm": (1.0, 2.0, 4.0),
    "orientations_deg": (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0),
    "perturb_deg": 5.0,
    "scales": (1.0,),
    "pose": "orientation",
    "position_sd_mm": 3.0,
}
_EXPERIMENT_KEYS = ("id", "objects", "controller", "sensing", *_FACTOR_DEFAULTS)
SENSING_FIELDS = {
    "noise_rad": "noise_deg",
    "force_noise": "force_noise_n",
    "torque_noise": "torque_noise_nmm",
    "hold_squeeze": "hold_squeeze_n",
}
"""`ControllerParams` fields set by [sensing], by the key that sets them."""
_CONTROLLER_KEYS = tuple(f for f in FIELDS if f not in SENSING_FIELDS)
_MAY_BE_ZERO = ("dwell", "clearance", "link_margin")
_INTEGERS = {"recovery_attempts": (0, len(RECOVERY_FACTORS))}
"""[controller] keys that take whole numbers, with their (least, most)."""
_ID_PATTERN = re.compile(r"[a-z0-9_]+")
_MISSING = object()


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One [[experiment]] table with its defaults filled in and every value checked.

    Lengths in `*_mm` fields are millimetres, angles degrees. For pose = "random",
    `orientations_deg` is () and `perturb_deg` 0; for pose = "orientation",
    `position_sd_mm` is 0.
    """

    id: str
    objects: tuple[str, ...]
    """Built-in names (`canonical_spec`: with their changed dimensions), or absolute
    paths of mesh files."""
    scales: tuple[float, ...]
    controllers: tuple[str, ...]
    """Built-in names, or import paths `module:attribute` of `hgjax.Controller`s."""
    step_sizes_mm: tuple[float, ...]
    orientations_deg: tuple[float, ...]
    """Orientations about the world y axis; () means no orientation factor."""
    perturb_deg: float
    trials: int
    pose: str
    position_sd_mm: float
    controller: tuple[tuple[str, float], ...] = ()
    """`ControllerParams` overrides: the sweep's [controller], then this experiment's."""
    noise_rad: float = 0.0
    """Sensing noise: this experiment's `sensing.noise_deg`, else the sweep's."""
    sensing: str = "geometric"
    """One of `SENSING`: this experiment's `sensing.mode`, else the sweep's."""
    coacd_threshold: float | None = None
    """Physics sensing: the CoACD threshold of the objects' convex pieces
    (`scenes.decompose.Coacd`); None for geometric sensing."""
    force_noise: float = 0.0
    """Physics sensing: the load cells' force noise, N (`sensing.force_noise_n`)."""
    torque_noise: float = 0.0
    """Physics sensing: the load cells' torque noise, N m (`sensing.torque_noise_nmm`)."""
    hold_squeeze: float = 1.0
    """Physics sensing: the hold test's squeeze, N (`sensing.hold_squeeze_n`)."""

    def coacd(self) -> Coacd | None:
        """The decomposition parameters of physics sensing (None: geometric)."""
        return None if self.coacd_threshold is None else Coacd(threshold=self.coacd_threshold)

    def params(self) -> ControllerParams:
        """The experiment's controller parameters; step size and controller come per trial."""
        return ControllerParams(
            **dict(self.controller),
            noise_rad=self.noise_rad,
            force_noise=self.force_noise,
            torque_noise=self.torque_noise,
            hold_squeeze=self.hold_squeeze,
        )


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A checked sweep file."""

    name: str
    seed: int
    path: Path | None
    """The file it was read from (absolute), None when parsed from text."""
    experiments: tuple[Experiment, ...]
    controller: dict[str, float]
    """Overrides of `ControllerParams` numeric fields from [controller]."""
    noise_rad: float
    sensing: str
    """[sensing] mode: each experiment's unless it says otherwise."""
    chunk_size: int | None
    """Trials per batch; None: the default for the device (`program.default_chunk`)."""
    record: int
    text: str
    """The file's exact contents, kept so a run can store the sweep it ran."""


def load_sweep(path: str | Path) -> Sweep:
    """Reads and checks a sweep file; mesh paths resolve relative to its folder.

    Raises:
        UserError: the file is missing, unreadable, not TOML or not a valid sweep.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise UserError(f"{path}: cannot read the sweep file: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: the sweep file is not UTF-8 text") from None
    sweep = parse_sweep(text, source=str(path), base_dir=path.parent)
    return dataclasses.replace(sweep, path=path.resolve())


def parse_sweep(text: str, source: str = "<sweep>", base_dir: str | Path = Path(".")) -> Sweep:
    """Checks sweep TOML text.

    Args:
        text: the TOML text.
        source: how messages name the file.
        base_dir: folder that relative mesh paths are resolved against.

    Raises:
        UserError: one line naming `source` and the field at fault.
    """
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as err:
        message = " ".join(str(err).split())
        raise UserError(f"{source}: invalid TOML: {message}") from None
    _check_keys(doc, _TOP_KEYS, source)
    defaults = dict(_FACTOR_DEFAULTS)
    base_dir = Path(base_dir)
    defaults_table = _table(doc, "defaults", source)
    defaults.update(_check_factors(defaults_table, f"{source}: [defaults]", base_dir))
    controller = _check_controller(_table(doc, "controller", source), f"{source}: [controller]")
    sensing = _check_sensing(doc.get("sensing", {}), f"{source}: [sensing]", _SENSING_DEFAULT)
    defaults.update(controller=controller, **sensing)
    run = _table(doc, "run", source)
    _check_keys(run, ("chunk_size", "record"), f"{source}: [run]")
    return Sweep(
        name=_check_name(doc.get("name", _MISSING), source),
        seed=_check_int(doc.get("seed", 0), source, "seed", 0),
        path=None,
        experiments=_check_experiments(doc.get("experiment", _MISSING), defaults, source, base_dir),
        controller=controller,
        noise_rad=sensing["noise_rad"],
        sensing=sensing["sensing"],
        chunk_size=(
            _check_int(run["chunk_size"], f"{source}: [run]", "chunk_size", 1)
            if "chunk_size" in run
            else None
        ),
        record=_check_int(run.get("record", 0), f"{source}: [run]", "record", 0),
        text=text,
    )


def metres(mm):
    """Millimetres of the sweep's `*_mm` fields and columns as the metres of the trial:
    the one conversion, so every path turns a length into the same float."""
    return mm / 1000.0


def plan(sweep: Sweep) -> dict:
    """Counts cells and trials per experiment.

    Returns:
        `{"experiments": [{"experiment", "trials", "objects", "cells"}, ...], "trials": total}`.
    """
    rows = [
        {"experiment": e.id, "trials": _cell_count(e) * e.trials,
         "objects": [object_label(s) for s in e.objects], "cells": _cell_count(e)}
        for e in sweep.experiments
    ]  # fmt: skip
    return {"experiments": rows, "trials": sum(r["trials"] for r in rows)}


def expand(sweep: Sweep) -> pd.DataFrame:
    """One row per trial, columns `COLUMNS`, in the order given in the module docstring.

    `orientation_deg` is NaN without an orientation factor or for a random pose;
    `perturb_deg` is the perturbation actually drawn (NaN for a random pose); positions are
    metres; the quaternion is the object's orientation, wxyz (MuJoCo order), w >= 0.
    """
    frame = pd.concat([_experiment_frame(sweep.seed, e) for e in sweep.experiments])
    frame["trial_id"] = np.arange(len(frame), dtype=np.int64)
    return frame.reset_index(drop=True)


# --------------------------------------------------------------------------- expansion


def _cell_count(exp: Experiment) -> int:
    factors = (exp.objects, exp.scales, exp.controllers, exp.step_sizes_mm)
    return math.prod(map(len, factors)) * max(1, len(exp.orientations_deg))


def _experiment_frame(sweep_seed: int, exp: Experiment) -> pd.DataFrame:
    """The rows of one experiment (all columns but trial_id), in expansion order."""
    trials = itertools.product(
        exp.objects, exp.scales, exp.controllers, exp.step_sizes_mm,
        exp.orientations_deg or (None,), range(exp.trials),
    )  # fmt: skip
    rows, draws, cells = [], {}, {}
    labels = {spec: object_label(spec) for spec in exp.objects}  # one parse per object, not per row
    names = {c: json.dumps(c) for c in exp.controllers}
    for spec, scale, controller, step, orientation, trial in trials:
        label = labels[spec]
        cell = (label, scale, step, orientation)
        if cell not in cells:  # the identity's JSON but the trial, once per cell
            cells[cell] = _json_items([sweep_seed, exp.id, *cell])
        identity = f"{cells[cell]},{trial}"  # (sweep_seed, exp.id, label, ..., trial)
        if identity not in draws:  # the other controller's twin: same pose
            draws[identity] = _draw_pose(exp, _digest(f'"pose",{identity}'))
        seed = int.from_bytes(_digest(f'"trial",{identity},{names[controller]}')[:8], "little") >> 1
        angle = math.nan if orientation is None else orientation
        perturb, *pose = draws[identity]
        rows.append((exp.id, label, spec, scale, controller, step, angle, perturb, trial, seed,
                     *pose))  # fmt: skip
    frame = pd.DataFrame(rows, columns=COLUMNS[:-1]).astype({"trial": np.int64, "seed": np.int64})
    if exp.pose == "orientation":
        angles = frame["orientation_deg"].fillna(0.0) + frame["perturb_deg"]
        xyzw = Rotation.from_euler("y", angles.to_numpy()[:, None], degrees=True).as_quat(
            canonical=True
        )
        frame[["quat_w", "quat_x", "quat_y", "quat_z"]] = xyzw[:, [3, 0, 1, 2]]
    return frame


def _digest(items: str) -> bytes:
    """SHA-256 of the JSON list of `items` (`_json_items`): stable across runs, platforms
    and Python versions."""
    return hashlib.sha256(f"[{items}]".encode()).digest()


def _json_items(parts: list) -> str:
    """The items of `json.dumps(parts)`, compact, without the brackets: joined by commas,
    they and their list's brackets are `json.dumps` of the joined list."""
    return json.dumps(parts, separators=(",", ":"))[1:-1]


def _draw_pose(exp: Experiment, digest: bytes) -> tuple[float, ...]:
    """(perturb_deg, x, y, z, qw, qx, qy, qz) of one trial, drawn from its identity digest.

    For pose = "orientation" the quaternion is left NaN: `_experiment_frame` computes all of
    an experiment's rotations about y in one scipy call.
    """
    seed = int.from_bytes(digest[:16], "little")
    if exp.pose == "orientation":
        perturb = _uniform(seed, -exp.perturb_deg, exp.perturb_deg)
        return (perturb, 0.0, 0.0, 0.0) + (math.nan,) * 4
    rng = np.random.default_rng(seed)
    position = rng.normal(0.0, metres(exp.position_sd_mm), size=3)
    x, y, z, w = Rotation.random(None, rng).as_quat(canonical=True)  # scipy is xyzw
    return (math.nan, *map(float, position), float(w), float(x), float(y), float(z))


def _uniform(seed: int, low: float, high: float) -> float:
    """`np.random.default_rng(seed).uniform(low, high)`, without the Generator: its
    bit generator's first double (PCG64's 53 high bits) scaled as `uniform` scales it.
    A Generator made and called for each trial was half the time of a sweep's expansion
    (89 µs a trial against 44)."""
    raw = int(np.random.PCG64(seed).random_raw())
    return low + (high - low) * ((raw >> 11) * (1.0 / 9007199254740992.0))


# --------------------------------------------------------------------------- checks


def _show(value: Any) -> str:
    text = str(value).lower() if isinstance(value, bool) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fail(where: str, key: str, what: str, value: Any = _MISSING) -> NoReturn:
    got = "" if value is _MISSING else f", got {_show(value)}"
    raise UserError(f"{where}: {key} {what}{got}")


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(options)})"


def _check_keys(table: dict, allowed, where: str) -> None:
    for key, value in table.items():
        if key not in allowed:
            kind = f"section [{key}]" if isinstance(value, dict) else f"key {key!r}"
            raise UserError(f"{where}: unknown {kind}{_suggest(key, allowed)}")


def _table(doc: dict, key: str, source: str) -> dict:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        _fail(source, key, f"must be a table ([{key}])", value)
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_int(value: Any, where: str, key: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        _fail(where, key, f"must be an integer >= {minimum}", value)
    return value


def _check_number(value: Any, where: str, key: str, positive: bool = False) -> float:
    if not (_is_number(value) and (value > 0 if positive else value >= 0)):
        _fail(where, key, f"must be a {'positive' if positive else 'non-negative'} number", value)
    return float(value) + 0.0  # + 0.0 turns -0.0 into 0.0, so hashes agree


def _unique(values: tuple, where: str, key: str) -> tuple:
    for i, value in enumerate(values):
        if value in values[:i]:
            _fail(where, key, f"lists {_show(value)} twice")
    return values


def _check_positive_list(value: Any, where: str, key: str) -> tuple[float, ...]:
    if not (isinstance(value, list) and value and all(_is_number(v) and v > 0 for v in value)):
        _fail(where, key, "must be a non-empty list of positive numbers", value)
    return _unique(tuple(float(v) for v in value), where, key)


def _check_orientations(value: Any, where: str, key: str) -> tuple[float, ...]:
    if isinstance(value, dict):
        values = _orientation_range(value, where, key)
    elif isinstance(value, list) and all(_is_number(v) for v in value):
        values = tuple(float(v) + 0.0 for v in value)
    else:
        _fail(where, key, "must be a list of angles (deg) or a table {start, stop, step}", value)
    for v in values:
        if not -360 <= v <= 360:
            _fail(where, key, "values must lie in [-360, 360]", v)
    return _unique(values, where, key)


def _orientation_range(table: dict, where: str, key: str) -> tuple[float, ...]:
    _check_keys(table, ("start", "stop", "step"), f"{where}: {key}")
    bounds = {}
    for part in ("start", "stop", "step"):
        bounds[part] = table.get(part, _MISSING)
        if not _is_number(bounds[part]):
            _fail(where, f"{key}.{part}", "must be a number", bounds[part])
        if part != "step" and not -360 <= bounds[part] <= 360:
            _fail(where, f"{key}.{part}", "must lie in [-360, 360]", bounds[part])
    start, stop, step = bounds["start"], bounds["stop"], bounds["step"]
    if step <= 0:
        _fail(where, f"{key}.step", "must be > 0", step)
    if stop < start:
        _fail(where, f"{key}.stop", f"must be >= start ({_show(start)})", stop)
    span = (stop - start) / step  # may be inf for a step of 1e-320: compare before floor
    if span >= MAX_ORIENTATIONS:
        _fail(where, key, f"gives more than {MAX_ORIENTATIONS} orientations")
    count = math.floor(span + 1e-9) + 1  # the stop is inclusive
    return tuple(round(start + i * step, 9) + 0.0 for i in range(count))


def _check_half_width(value: Any, where: str, key: str) -> float:
    if not (_is_number(value) and 0 <= value <= 180):
        _fail(where, key, "must be a number in [0, 180] (degrees)", value)
    return float(value)


def _check_pose(value: Any, where: str, key: str) -> str:
    if value not in POSES:
        hint = _suggest(value, POSES) if isinstance(value, str) else ""
        _fail(where, key, f"must be one of {', '.join(map(repr, POSES))}{hint}", value)
    return value


def _check_controllers(value: Any, where: str, key: str, base_dir: Path) -> tuple[str, ...]:
    """Built-in controllers and import paths, each import checked (`controllers.resolve`)."""
    if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
        _fail(
            where,
            key,
            f"must be a non-empty list of {', '.join(CONTROLLERS)} or 'module:attribute' names",
            value,
        )
    for v in value:
        if not laws.is_import_path(v) and v not in CONTROLLERS:
            _fail(
                where,
                key,
                f"has unknown name {v!r}{_suggest(v, CONTROLLERS)}; a controller of your own "
                "is named by its import path, 'module:attribute'",
            )
        try:
            laws.resolve(v, base_dir)
        except UserError as err:
            raise UserError(f"{where}: {key}: {err}") from None
    return _unique(tuple(value), where, key)


_FACTOR_CHECKS = {
    "trials": lambda v, w, k: _check_int(v, w, k, 1),
    "controllers": _check_controllers,
    "step_sizes_mm": _check_positive_list,
    "orientations_deg": _check_orientations,
    "perturb_deg": _check_half_width,
    "scales": _check_positive_list,
    "pose": _check_pose,
    "position_sd_mm": _check_number,
}


def _check_factors(table: dict, where: str, base_dir: Path) -> dict[str, Any]:
    _check_keys(table, _FACTOR_CHECKS, where)
    out = {}
    for key, value in table.items():
        if key == "controllers":  # the one factor that reads files: its modules
            out[key] = _check_controllers(value, where, key, base_dir)
        else:
            out[key] = _FACTOR_CHECKS[key](value, where, key)
    return out


def _check_name(value: Any, source: str) -> str:
    if value is _MISSING:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(source).stem).strip("_")
        return stem or "sweep"
    if not (isinstance(value, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", value)):
        _fail(source, "name", "must be a non-empty string of letters, digits, '_', '.', '-'", value)
    return value


def _check_controller(table: dict, where: str) -> dict[str, float]:
    for key, hint in (
        ("step_size", "it is set per trial from step_sizes_mm"),
        *((f, f"set [sensing] {key} instead") for f, key in SENSING_FIELDS.items()),
    ):
        if key in table:
            raise UserError(f"{where}: {key} cannot be set here: {hint}")
    _check_keys(table, _CONTROLLER_KEYS, where)
    out = {}
    for key, value in table.items():
        if key in _INTEGERS:
            least, most = _INTEGERS[key]
            if _check_int(value, where, key, least) > most:
                _fail(where, key, f"must be an integer from {least} to {most}", value)
            out[key] = float(value)
        else:
            out[key] = _check_number(value, where, key, positive=key not in _MAY_BE_ZERO)
    return out


_SENSING_DEFAULT = {
    "sensing": "geometric",
    "noise_rad": 0.0,
    "coacd_threshold": None,
    "force_noise": 0.0,
    "torque_noise": 0.0,
    "hold_squeeze": ControllerParams().hold_squeeze,
}
_MODE_KEYS = {
    "geometric": ("noise_deg",),
    "physics": ("coacd_threshold", "force_noise_n", "torque_noise_nmm", "hold_squeeze_n"),
}
"""The [sensing] keys of each mode: one written where the mode is another is refused;
inherited by an experiment that switches mode, it is dropped."""


def _check_sensing(value: Any, where: str, inherited: dict) -> dict:
    """[sensing] (or an experiment's `sensing`): a mode alone ("physics") or a table of
    `mode` and the mode's own keys (`_MODE_KEYS`); unset keys inherited. As the
    `Experiment` fields `sensing`, `noise_rad`, `coacd_threshold`, `force_noise`,
    `torque_noise`, `hold_squeeze`."""
    table = {"mode": value} if isinstance(value, str) else value
    if not isinstance(table, dict):
        _fail(
            where,
            "sensing",
            "must be a mode (" + " or ".join(map(repr, SENSING)) + ") or a table",
            value,
        )
    _check_keys(table, ("mode", *itertools.chain(*_MODE_KEYS.values())), where)
    out = dict(inherited)
    if "mode" in table:
        mode = table["mode"]
        if mode not in SENSING:
            hint = _suggest(mode, SENSING) if isinstance(mode, str) else ""
            _fail(where, "mode", f"must be one of {', '.join(map(repr, SENSING))}{hint}", mode)
        out["sensing"] = mode
    mode = out["sensing"]
    for other, keys in _MODE_KEYS.items():
        for key in keys:
            if other != mode and key in table:
                _fail(where, key, f"applies only to mode = {other!r}")
    if mode == "geometric":
        if "noise_deg" in table:
            out["noise_rad"] = math.radians(_check_number(table["noise_deg"], where, "noise_deg"))
        unused = ("coacd_threshold", "force_noise", "torque_noise", "hold_squeeze")
        return {**out, **{k: _SENSING_DEFAULT[k] for k in unused}}
    out["noise_rad"] = 0.0
    if "force_noise_n" in table:
        out["force_noise"] = _check_number(table["force_noise_n"], where, "force_noise_n")
    if "torque_noise_nmm" in table:
        nmm = _check_number(table["torque_noise_nmm"], where, "torque_noise_nmm")
        out["torque_noise"] = nmm / 1000.0
    if "hold_squeeze_n" in table:
        squeeze = _check_number(table["hold_squeeze_n"], where, "hold_squeeze_n", positive=True)
        out["hold_squeeze"] = squeeze
    if "coacd_threshold" in table:
        th = table["coacd_threshold"]
        if not (_is_number(th) and 0 < th <= 1):
            _fail(where, "coacd_threshold", "must be a number in (0, 1]", th)
        out["coacd_threshold"] = float(th)
    elif out["coacd_threshold"] is None:
        out["coacd_threshold"] = Coacd().threshold
    return out


def _check_experiments(value: Any, defaults: dict, source: str, base_dir: Path):
    if value is _MISSING or value == []:
        raise UserError(f"{source}: experiment: no experiments; add at least one [[experiment]]")
    if not (isinstance(value, list) and all(isinstance(t, dict) for t in value)):
        _fail(source, "experiment", "must be an array of tables ([[experiment]])", value)
    experiments = tuple(
        _check_experiment(t, i, defaults, source, base_dir) for i, t in enumerate(value)
    )
    ids = [e.id for e in experiments]
    for i, exp_id in enumerate(ids):
        if exp_id in ids[:i]:
            raise UserError(f"{source}: experiment #{i + 1}: id {exp_id!r} is used twice")
    return experiments


def _check_experiment(table: dict, index: int, defaults: dict, source: str, base_dir: Path):
    where = f"{source}: experiment #{index + 1}"
    _check_keys(table, _EXPERIMENT_KEYS, where)
    exp_id = table.get("id", _MISSING)
    if exp_id is _MISSING:
        _fail(where, "id", "is required: a string of [a-z0-9_]")
    if not (isinstance(exp_id, str) and _ID_PATTERN.fullmatch(exp_id)):
        _fail(where, "id", "must be a non-empty string of [a-z0-9_]", exp_id)
    where = f"{source}: experiment {exp_id!r}"
    objects = _check_objects(table.get("objects", _MISSING), where, base_dir)
    own = {k: v for k, v in table.items() if k in _FACTOR_CHECKS}
    explicit = _check_factors(own, where, base_dir)
    fields = {**defaults, **explicit}
    own = _check_controller(_table(table, "controller", where), f"{where}: controller")
    fields["controller"] = tuple({**defaults["controller"], **own}.items())
    inherited = {k: defaults[k] for k in _SENSING_DEFAULT}
    fields.update(_check_sensing(table.get("sensing", {}), f"{where}: sensing", inherited))
    if fields["pose"] == "random":
        for key, off in (("orientations_deg", ()), ("perturb_deg", 0.0)):
            if explicit.get(key, off) != off:
                _fail(where, key, "does not apply to pose = 'random' (uniform over SO(3))")
            fields[key] = off
    else:
        if "position_sd_mm" in explicit:
            _fail(where, "position_sd_mm", "applies only to pose = 'random'")
        fields["position_sd_mm"] = 0.0
    return Experiment(id=exp_id, objects=objects, **fields)


def _check_objects(value: Any, where: str, base_dir: Path) -> tuple[str, ...]:
    if value is _MISSING:
        _fail(where, "objects", "is required: a list of object names or mesh paths")
    if not (isinstance(value, list) and value and all(isinstance(v, str) and v for v in value)):
        _fail(where, "objects", "must be a non-empty list of object names or mesh paths", value)
    specs = tuple(_resolve_object(v, where, base_dir) for v in value)
    labels = [object_label(s) for s in specs]
    for i, label in enumerate(labels):
        if label in labels[:i]:
            _fail(where, "objects", f"has two objects labelled {label!r}")
    return specs


def _resolve_object(name: str, where: str, base_dir: Path) -> str:
    try:
        builtin = parse_builtin(name)
    except UserError as err:
        raise UserError(f"{where}: objects: {err}") from None
    if builtin is not None:
        try:
            object_label(name)
        except UserError as err:
            raise UserError(f"{where}: objects: {err}") from None
        return canonical_spec(name)
    path = base_dir / name
    try:
        path = path.resolve()
        found = path.is_file()
    except (OSError, ValueError):  # e.g. a NUL byte in the name
        found = False
    if not found:
        hint = difflib.get_close_matches(name, OBJECT_NAMES, n=1)
        hint = f" (did you mean {hint[0]!r}?)" if hint else ""
        _fail(
            where,
            "objects",
            f"has {name!r}, neither a built-in object "
            f"({', '.join(OBJECT_NAMES)}) nor a mesh file ({str(path)!r} not found){hint}",
        )
    return str(path)
