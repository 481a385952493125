"""Object meshes for the grasp scenes: named primitives, user mesh files, and a disk cache.

All geometry is in metres and centred (bounding-box centre) at the origin. Every mesh that
leaves this module is watertight, one body, and wound with outward normals; anything else
is refused with a one-line `UserError`.
"""

import contextlib
import difflib
import hashlib
import json
import math
import os
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np
import trimesh

from hgjax.errors import UserError

OBJECT_NAMES = ("sphere", "cube", "concave_cube", "capped_cylinder")
# Bump when any builder's geometry changes, so stale cache entries are never read.
BUILDER_VERSION = 3
MESH_SUFFIXES = (".stl", ".obj", ".ply")
# The object must fit between the fingers and still be big enough to touch (metres).
MIN_EXTENT = 0.005
MAX_EXTENT = 0.2
# A volume below this fraction of the bounding cube (extent^3) counts as flat.
_DEGENERATE_FRACTION = 1e-6


# --------------------------------------------------------------------------- builders


def _sphere() -> trimesh.Trimesh:
    """Icosphere of radius 0.030 m (1280 triangles)."""
    return trimesh.creation.icosphere(subdivisions=3, radius=0.030)


def _cube() -> trimesh.Trimesh:
    """Box of side 0.050 m (12 triangles)."""
    return trimesh.creation.box(extents=(0.050, 0.050, 0.050))


def _concave_cube() -> trimesh.Trimesh:
    """Box of side 0.056 m with a radius-0.019 m hemispherical dimple in each face.

    The dimple spheres are centred on the face centres; neighbouring spheres sit
    0.028*sqrt(2) = 0.0396 m apart (> 2 * 0.019), so dimples never touch and each face
    keeps a flat rim only near its edges and corners.
    """
    half, radius = 0.028, 0.019
    box = trimesh.creation.box(extents=(2 * half, 2 * half, 2 * half))
    centres = [s * half * axis for axis in np.eye(3) for s in (1.0, -1.0)]
    dimples = [
        trimesh.creation.icosphere(subdivisions=3, radius=radius).apply_translation(c)
        for c in centres
    ]
    return trimesh.boolean.difference([box, *dimples], engine="manifold")


def _capped_cylinder() -> trimesh.Trimesh:
    """Cylinder along x (radius 0.022 m, length 0.060 m) whose +x cap is a shallow dish.

    The dish is a spherical cap of depth 0.006 m and rim radius 0.017 m, so the +x end
    keeps a flat annulus from r = 0.017 to 0.022 m and a sharp edge at the dish rim; the
    -x end is flat.
    """
    radius, length, depth, rim = 0.022, 0.060, 0.006, 0.017
    cylinder = trimesh.creation.cylinder(radius=radius, height=length, sections=64)
    to_x = trimesh.transformations.rotation_matrix(np.pi / 2, (0.0, 1.0, 0.0))
    cylinder.apply_transform(to_x)
    sphere_radius = (rim**2 + depth**2) / (2 * depth)
    # A UV sphere with its pole on the cylinder axis makes the dish axisymmetric, with
    # the deepest point exactly on the axis and 64 sections to match the cylinder.
    cutter = trimesh.creation.uv_sphere(radius=sphere_radius, count=(64, 32))
    cutter.apply_transform(to_x)
    cutter.apply_translation((length / 2 + sphere_radius - depth, 0.0, 0.0))
    return trimesh.boolean.difference([cylinder, cutter], engine="manifold")


_BUILDERS = {
    "sphere": _sphere,
    "cube": _cube,
    "concave_cube": _concave_cube,
    "capped_cylinder": _capped_cylinder,
}


# --------------------------------------------------------------------------- resolving specs


def _is_path(spec: str) -> bool:
    """Whether `spec` names a file rather than a built-in object."""
    if spec in OBJECT_NAMES:
        return False
    return bool(Path(spec).suffix) or "/" in spec or os.sep in spec or Path(spec).exists()


def _unknown_name(spec: str) -> UserError:
    """The refusal for a name that is neither a built-in object nor a path."""
    close = difflib.get_close_matches(spec, OBJECT_NAMES, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return UserError(
        f"unknown object {spec!r}: {hint}valid names are {', '.join(OBJECT_NAMES)}, "
        f"or give a path to an {'/'.join(s[1:].upper() for s in MESH_SUFFIXES)} file"
    )


def object_label(spec: str | os.PathLike) -> str:
    """Short label for an object spec: the built-in name, or the mesh file's stem.

    Raises:
        UserError: `spec` is neither a built-in name nor path-like.
    """
    spec = os.fspath(spec)
    if _is_path(spec):
        return Path(spec).stem
    if spec not in OBJECT_NAMES:
        raise _unknown_name(spec)
    return spec


def _check_scale(scale: float) -> float:
    """Return `scale` as a float, refusing non-numbers, non-finite and non-positive values."""
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise UserError(f"object scale must be a number, got {scale!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise UserError(f"object scale must be a finite number > 0, got {scale!r}")
    return value


def _read_file(path: Path, spec: str) -> bytes:
    """Check a mesh file's path and extension and return its bytes."""
    if not path.exists():
        raise UserError(f"mesh file {spec}: file not found")
    if path.is_dir():
        raise UserError(f"mesh file {spec}: is a directory, not a mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UserError(
            f"mesh file {spec}: unsupported extension {path.suffix!r}; "
            f"use one of {', '.join(MESH_SUFFIXES)}"
        )
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UserError(f"mesh file {spec}: cannot read it ({exc.strerror or exc})") from exc


def _parse_file(path: Path, spec: str) -> trimesh.Trimesh:
    """Parse a mesh file and move its bounding-box centre to the origin."""
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # parsers raise anything (struct.error, KeyError, ...)
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise UserError(f"mesh file {spec}: cannot parse it ({reason})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UserError(
            f"mesh file {spec}: no triangles could be read; is it a valid "
            f"{path.suffix[1:].upper()} file?"
        )
    mesh.remove_unreferenced_vertices()
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


# --------------------------------------------------------------------------- validation


def _make_solid(mesh: trimesh.Trimesh, where: str) -> trimesh.Trimesh:
    """Refuse meshes that are not one closed, non-flat solid; fix inward winding in place.

    Args:
        mesh: the mesh to check (modified in place when its winding needs fixing).
        where: how messages name the object, e.g. "mesh file bunny.stl".
    """
    if len(mesh.faces) == 0:
        raise UserError(f"{where}: the mesh is empty (no triangles)")
    if not mesh.is_watertight:
        raise UserError(f"{where}: the mesh is not watertight (it has holes or open edges)")
    bodies = len(mesh.split(only_watertight=False))
    if bodies != 1:
        raise UserError(f"{where}: the mesh has {bodies} separate bodies; give a single solid")
    # A flat mesh makes trimesh divide by its zero volume; the refusal below says it better.
    with np.errstate(divide="ignore", invalid="ignore"):
        if not mesh.is_winding_consistent or mesh.volume < 0:
            trimesh.repair.fix_normals(mesh)
        volume = float(mesh.volume)
    if not mesh.is_winding_consistent or volume < 0:
        raise UserError(f"{where}: the faces cannot be wound consistently outward")
    extent = float(mesh.extents.max())
    if extent <= 0 or volume <= _DEGENERATE_FRACTION * extent**3:
        raise UserError(f"{where}: the mesh is degenerate (it encloses almost no volume)")
    return mesh


def _check_size(mesh: trimesh.Trimesh, where: str) -> None:
    """Refuse objects whose largest bounding-box extent does not fit between the fingers."""
    extent = float(mesh.extents.max())
    if MIN_EXTENT <= extent <= MAX_EXTENT:
        return
    hint = ""
    if extent > MAX_EXTENT and MIN_EXTENT <= extent / 1000 <= MAX_EXTENT:
        hint = "; it looks like millimetres: convert to metres (e.g. scale 0.001)"
    size = "too large" if extent > MAX_EXTENT else "too small"
    raise UserError(
        f"{where}: {size}: largest extent after scaling is {extent:.4g} m, must be between "
        f"{MIN_EXTENT} and {MAX_EXTENT} m to fit between the fingers{hint}"
    )


# --------------------------------------------------------------------------- cache


def _cache_dir() -> Path:
    """Cache directory: `$HGJAX_CACHE`, else `~/.cache/hgjax`."""
    return Path(os.environ.get("HGJAX_CACHE") or Path.home() / ".cache" / "hgjax")


def _cache_path(source: str, scale: float) -> Path:
    """Cache file for one (source, scale, builder version); `source` pins the geometry."""
    key = json.dumps([source, repr(scale), BUILDER_VERSION])
    return _cache_dir() / f"mesh-{hashlib.sha256(key.encode()).hexdigest()}.npz"


def _from_arrays(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """Mesh over exactly these arrays (no merging or reordering), so hits equal misses."""
    return trimesh.Trimesh(
        vertices=np.asarray(vertices, dtype=np.float64),
        faces=np.asarray(faces, dtype=np.int64),
        process=False,
    )


def _read_cache(path: Path) -> trimesh.Trimesh | None:
    """The cached mesh at `path`, or None when absent or unreadable (then it is rebuilt)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return _from_arrays(data["vertices"], data["faces"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _write_cache(path: Path, mesh: trimesh.Trimesh) -> None:
    """Write `mesh` atomically (tmp file + rename) so readers never see half a file."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, vertices=mesh.vertices, faces=mesh.faces)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as exc:
        # The cache only saves time; a read-only home must not stop a run.
        warnings.warn(f"hgjax: cannot write mesh cache {path}: {exc}", stacklevel=3)


# --------------------------------------------------------------------------- public API


def load_object(spec: str | os.PathLike, scale: float = 1.0) -> trimesh.Trimesh:
    """Build or load an object mesh, scaled about the origin, through the disk cache.

    Args:
        spec: one of `OBJECT_NAMES`, or a path to an STL/OBJ/PLY file.
        scale: factor multiplying the geometry about the origin (e.g. 0.5, 1.5).

    Returns:
        A watertight single-body mesh in metres, outward-wound, bounding-box centred at
        the origin (vertices float64 (V, 3), faces int64 (T, 3)).

    Raises:
        UserError: bad name, file, mesh or scale (one line naming the object).
    """
    spec = os.fspath(spec)
    scale = _check_scale(scale)
    is_path = _is_path(spec)
    if is_path:
        path = Path(spec)
        data = _read_file(path, spec)
        # The bytes' hash, not the mtime, decides whether an edited file is rebuilt.
        source = f"{path.resolve()}:{hashlib.sha256(data).hexdigest()}"
        where = f"mesh file {spec}"
    elif spec in OBJECT_NAMES:
        source, where = spec, f"object {spec!r}"
    else:
        raise _unknown_name(spec)

    cache = _cache_path(source, scale)
    cached = _read_cache(cache)
    if cached is not None:
        return cached

    mesh = _parse_file(path, spec) if is_path else _BUILDERS[spec]()
    mesh.apply_scale(scale)
    _make_solid(mesh, where)
    _check_size(mesh, where)
    mesh = _from_arrays(mesh.vertices, mesh.faces)
    _write_cache(cache, mesh)
    return mesh


def summary(mesh: trimesh.Trimesh) -> dict:
    """JSON-ready description of a mesh.

    Returns:
        dict with `triangles` (int), `watertight` (bool), `volume` and `hull_volume`
        (float, m^3), `bbox_min` and `bbox_max` (3 floats each, m), `bodies` (int).
    """
    return {
        "triangles": int(len(mesh.faces)),
        "watertight": bool(mesh.is_watertight),
        "volume": float(mesh.volume),
        "hull_volume": float(mesh.convex_hull.volume),
        "bbox_min": [float(x) for x in mesh.bounds[0]],
        "bbox_max": [float(x) for x in mesh.bounds[1]],
        "bodies": int(len(mesh.split(only_watertight=False))),
    }
