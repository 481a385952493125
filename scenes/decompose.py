"""An object as convex pieces, for physics sensing: MJX collides a mesh as its convex hull.

A convex mesh is one piece, its hull. Any other is cut by CoACD, which takes from tens of
seconds to minutes on a laptop CPU (bench/decomposition.py), so a decomposition is kept
on disk, keyed on what decides it: the mesh's bytes, CoACD's version and its parameters.
The objects of the shipped sweeps also come with their decompositions (`SHIPPED`): a
key that matches one of those files is read from it, so CI and a fresh checkout never
run CoACD for them.

The threshold is chosen by measurement (bench/decomposition.py, README "Physics
sensing"): where a rounded fingertip's sensed normal stops improving with more pieces,
since every piece costs each MJX step a collision test.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import warnings
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
import trimesh

from hgjax.files import atomic_write, cache_dir

SHIPPED = Path(__file__).parent / "pieces"
"""Decompositions shipped with hgjax (`ship`), one .npz per object, read when their key
matches."""


class Coacd(NamedTuple):
    """CoACD's parameters (`coacd.run_coacd` keywords); every one is part of the key."""

    threshold: float = 0.05
    """Concavity threshold: smaller cuts finer, into more pieces (bench/decomposition.py)."""
    preprocess_mode: str = "on"
    """Remesh into a manifold first. "auto" remeshes only a mesh it finds non-manifold,
    and CoACD 1.0.14 then aborts on the capped cylinder's zero-area slivers."""
    max_convex_hull: int = -1
    """No cap on the pieces: the threshold alone decides."""
    seed: int = 0


DEFAULT = Coacd()


def pieces(mesh: trimesh.Trimesh, params: Coacd = DEFAULT) -> list[np.ndarray]:
    """The convex pieces of `mesh`, each as its hull's vertices (V, 3) float64 in the
    mesh's frame: one piece (the hull) for a convex mesh, else CoACD's, through the
    shipped files and the disk cache."""
    if mesh.is_convex:
        return [np.asarray(mesh.convex_hull.vertices, np.float64)]
    key = decomposition_key(mesh, params)
    for path in sorted(SHIPPED.glob("*.npz")):
        found = _read(path, key)
        if found is not None:
            return found
    cached = cache_dir() / f"pieces-{hashlib.sha256(key.encode()).hexdigest()}.npz"
    found = _read(cached, key)
    if found is None:
        found = _coacd(mesh, params)
        _write(cached, key, found)
    return found


def decomposition_key(mesh: trimesh.Trimesh, params: Coacd) -> str:
    """What decides a decomposition: the mesh's arrays, CoACD's version, its parameters."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    version = importlib.metadata.version("coacd")
    return json.dumps([digest.hexdigest(), version, params._asdict()], sort_keys=True)


def ship(mesh: trimesh.Trimesh, name: str, params: Coacd = DEFAULT) -> Path:
    """Write `mesh`'s decomposition as the shipped file `SHIPPED/name.npz` (run by hand
    when a shipped sweep's object or `Coacd`'s defaults change)."""
    SHIPPED.mkdir(exist_ok=True)
    path = SHIPPED / f"{name}.npz"
    _write(path, decomposition_key(mesh, params), pieces(mesh, params))
    return path


def _coacd(mesh: trimesh.Trimesh, params: Coacd) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), **params._asdict())
    # MuJoCo takes a mesh's hull anyway: keep the hull's vertices only.
    return [np.asarray(trimesh.Trimesh(v, f).convex_hull.vertices, np.float64) for v, f in parts]


def _read(path: Path, key: str) -> list[np.ndarray] | None:
    """The pieces stored at `path` under `key`; None when absent, unreadable or another
    key (then the pieces come from elsewhere)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            return np.split(data["vertices"], np.cumsum(data["counts"])[:-1])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _write(path: Path, key: str, parts: list[np.ndarray]) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            counts = np.array([len(p) for p in parts], np.int64)
            np.savez_compressed(f, key=np.str_(key), vertices=np.concatenate(parts), counts=counts)

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, write)
    except OSError as exc:
        # The cache only saves time; a read-only home must not stop a run.
        warnings.warn(f"hgjax: cannot write decomposition cache {path}: {exc}", stacklevel=3)
