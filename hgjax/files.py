"""Files every layer writes the same way: atomically, and under one cache directory."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Write `path` as `write(tmp)` writes a temporary file beside it, then rename it into
    place: a reader, or a run killed midway, never sees half a file. The temporary file
    is removed if `write` fails. Returns `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def cache_dir() -> Path:
    """Where built meshes and compiled programs are kept: `$HGJAX_CACHE`, else
    `~/.cache/hgjax`."""
    return Path(os.environ.get("HGJAX_CACHE") or Path.home() / ".cache" / "hgjax")


CACHED = {
    "meshes": "mesh-*.npz",
    "programs": "programs/*.jax",
    "executables": "executables/*.pkl",
    "XLA executables": "xla/*",
    "warm starts": "starts/*.npz",
}
"""What hgjax keeps under `cache_dir()`, by kind, as glob patterns: built meshes
(`scenes/objects.py`), traced programs and their executables
(`hgjax/host/program_cache.py`), JAX's compilation cache (`hgjax/host/program.py`) and
the first chunks' arguments (`hgjax/host/warm.py`). `clear_cache` removes these and nothing
else, whatever else the folder holds."""


def cached_files() -> dict[str, list[Path]]:
    """The files of each kind in `CACHED` now."""
    root = cache_dir()
    return {
        kind: sorted(p for p in root.glob(pattern) if p.is_file())
        for kind, pattern in CACHED.items()
    }


def clear_cache() -> tuple[int, int]:
    """Remove every file of `CACHED`. Returns (files, bytes) removed."""
    files = [p for found in cached_files().values() for p in found]
    size = 0
    for path in files:
        size += path.stat().st_size
        path.unlink(missing_ok=True)
    return len(files), size
