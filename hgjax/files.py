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
