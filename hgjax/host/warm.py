"""A warm start: a run's first chunk dispatched before the sweep is expanded or the model built.

A run whose program is kept (`program_cache`) still spent most of its start on the host:
importing pandas, SciPy, trimesh and MJX, expanding the sweep (a digest per trial) and
building the model (the meshes, `mjx.put_model`), all to make the arrays that program
reads. So a run also keeps those arrays: the flat arguments of its first chunk (the
model, the controllers' parameters, the chunk's trials and count) in
`cache_dir()/starts`, under a key of everything they are made from (`key_parts`): the
sweep file's text, the command's chunk size and lanes, every file of `hgjax` and
`scenes`, the versions of the packages that make them, JAX's settings, the devices and
the CPU's cores. A later run of that key into a run directory without finished chunks
(`start`) loads them and the program, dispatches the chunk, and does the rest — the
imports, the expansion, the model — while it runs.

They are kept only where that key names everything (`keepable`): built-in objects and
controllers only (a mesh file or a user's module could change under the same sweep
text), one process on one device. Nothing here imports more than JAX.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import os
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from hgjax import profile
from hgjax.files import atomic_write, cache_dir
from hgjax.host import program_cache

STARTS = "starts"
"""The folder under `cache_dir()`."""
SOURCES = ("hgjax", "scenes")
"""Everything that turns a sweep's text into the first chunk's arguments: the expansion,
the columns, the meshes, the model, the program."""
PACKAGES = (*program_cache.PACKAGES, "scipy", "pandas", "trimesh", "coacd")
"""The packages the arguments are made with (poses by SciPy, meshes by trimesh, a
physics object's pieces by CoACD), beside those of the program."""


@functools.cache
def sources_digest() -> str:
    """sha256 of every file under `SOURCES` (Python caches left out), names and contents."""
    return program_cache.digest_of(program_cache.files_under(SOURCES))


def key_parts(text: str, chunk_size: int | None, lanes: int | None, devices) -> dict:
    """Everything the first chunk's arguments and program depend on, for the sweep
    `text` run with the command's `chunk_size` and `lanes` (None: not given) on `devices`."""
    return {
        "sweep": hashlib.sha256(text.encode()).hexdigest(),
        "chunk_size": chunk_size,
        "lanes": lanes,
        "sources": sources_digest(),
        "versions": program_cache.versions(PACKAGES),
        "config": program_cache.config(),
        "backend": program_cache.backend(devices),
        "cores": os.cpu_count(),  # the CPU devices a command gets (`cores.every_core`)
    }


def key(text: str, chunk_size: int | None, lanes: int | None, devices) -> str:
    return program_cache.hashed(key_parts(text, chunk_size, lanes, devices))


def keepable(specs, controllers, builtins, devices, process: tuple[int, int]) -> bool:
    """Whether a run's start can be kept: its objects (`specs`) and `controllers` are all
    built in (`builtins`: the built-in controllers' names), and one process runs them
    (on one device or several)."""
    from scenes.objects import parse_builtin

    return (
        process == (0, 1)
        and list(controllers) == list(builtins)
        and all(parse_builtin(spec) is not None for spec in specs)
    )


def path(key: str) -> Path:
    return cache_dir() / STARTS / f"{key}.npz"


def save(key: str, program, args, model, first: tuple[int, int], triangles: int) -> None:
    """Keep the flat leaves of a run's first chunk's arguments `args` (model, params,
    inputs, count, as its `program.Program` is called), the model's `model` first, for
    that program (its key, batch and lanes); `first`: the chunk's first and last trial
    ids; `triangles`: the model's padded triangle count."""
    leaves = jax.tree.leaves(args)
    scalars = {i: type(x).__name__ for i, x in enumerate(leaves) if program_cache.scalar(x)}
    if any(jax.typeof(leaf).weak_type for i, leaf in enumerate(leaves) if i not in scalars):
        return  # a weakly typed array would come back strong: another program's call
    info = {
        "scalars": scalars,
        "program": program.key,
        "batch": program.size,
        "lanes": program.lanes,
        "models": len(jax.tree.leaves(model)),
        "first": list(first),
        "triangles": triangles,
    }
    arrays = {f"leaf{i}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    try:
        path(key).parent.mkdir(parents=True, exist_ok=True)
        with_info = dict(info=np.array(json.dumps(info)), **arrays)
        atomic_write(path(key), lambda tmp: tmp.write_bytes(_npz(with_info)))
    except OSError as exc:
        warnings.warn(f"hgjax: cannot write start cache {path(key)}: {exc}", stacklevel=2)


def _npz(arrays: dict) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def load(key: str) -> tuple[dict, list[np.ndarray]] | None:
    """(meta, leaves) kept under `key`, or None when there is none or it does not read."""
    try:
        with np.load(path(key)) as data:
            info = json.loads(str(data["info"]))
            leaves = [data[f"leaf{i}"] for i in range(len(data.files) - 1)]
        for i, kind in info["scalars"].items():  # Python's scalars again, as given
            leaves[int(i)] = program_cache.SCALARS[kind](leaves[int(i)])
    except Exception:  # absent, truncated, or not ours: the run starts the long way
        return None
    return info, leaves


@dataclasses.dataclass
class Started:
    """A run's first chunk, dispatched by `start`: what the runner takes over."""

    text: str
    """The sweep file's text it was started from."""
    key: str
    program_key: str
    compiled: jax.stages.Compiled
    """The program's executable, over the flat arguments."""
    model: list
    """The model's flat leaves, on the device: every chunk of the program reads them."""
    first: tuple[int, int]
    """The first chunk's first and last trial ids."""
    outputs: dict
    """The first chunk's results as the program returns them, maybe still running."""
    meta: dict
    compile_s: float


def start(sweep_file: Path, chunk_size: int | None, lanes: int | None, out: Path):
    """Dispatch the first chunk of `sweep_file` run into `out` from what a run before
    kept (a `Started`), or None where nothing was kept for it or `out` holds finished
    chunks (the run then starts the long way)."""
    try:
        text = sweep_file.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None  # the long way says why
    if out.exists() and (not out.is_dir() or any((out / "chunks").glob("*.parquet"))):
        return None
    t0 = time.perf_counter()
    with profile.part("backend"):
        devices = jax.local_devices()
    if jax.process_count() != 1:
        return None
    with profile.part("arguments"):
        k = key(text, chunk_size, lanes, devices)
        kept = load(k)
    if kept is None:
        return None
    meta, leaves = kept
    program_cache.enable_compilation_cache()
    if len(devices) == 1:
        compiled = program_cache.load_compiled(meta["program"], leaves)
    else:  # the kept program's call lowers over arguments placed on the mesh: the long way
        compiled = program_cache.load_executable(meta["program"])
    if compiled is None:
        return None
    args = program_cache.placed(compiled, leaves)
    compile_s = time.perf_counter() - t0
    profile.mark("first trial")
    outputs = compiled(*args)  # dispatched: the host goes on while it runs
    return Started(
        text=text,
        key=k,
        program_key=meta["program"],
        compiled=compiled,
        model=args[: meta["models"]],
        first=tuple(meta["first"]),
        outputs=outputs,
        meta=meta,
        compile_s=compile_s,
    )
