"""Object meshes for the grasp scenes: named primitives, user mesh files, and a disk cache.

All geometry is in metres and centred (bounding-box centre) at the origin. Every mesh that
leaves this module is watertight, one body, and wound with outward normals; anything else
is refused with a one-line `UserError`.
"""

import difflib
import functools
import hashlib
import inspect
import json
import math
import os
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import trimesh

from hgjax.errors import UserError
from hgjax.files import atomic_write, cache_dir

# Bump when any builder's geometry changes, so stale cache entries are never read.
BUILDER_VERSION = 5
MESH_SUFFIXES = (".stl", ".obj", ".ply")
# The object must fit between the fingers and still be big enough to touch (metres).
MIN_EXTENT = 0.005
MAX_EXTENT = 0.2
# A volume below this fraction of the bounding cube (extent^3) counts as flat.
_DEGENERATE_FRACTION = 1e-6
_MM = 1e-3
FACET_MM = 3.0
"""Longest edge of the spherical cavities' triangles (mm, before scaling)."""


# --------------------------------------------------------------------------- builders
# Every builder takes its dimensions in millimetres as keyword arguments, so a variant of
# a built-in is data: `concave_cube(rim_mm=25)` in a sweep or on the command line.


def _sphere(radius_mm: float = 30.0) -> trimesh.Trimesh:
    """Icosphere (1280 triangles) of radius 30 mm: a convex object the hand spans easily."""
    return trimesh.creation.icosphere(subdivisions=3, radius=radius_mm * _MM)


def _cube(side_mm: float = 50.0) -> trimesh.Trimesh:
    """Box of side 50 mm (12 triangles): flat faces, parallel opposite pairs."""
    return trimesh.creation.box(extents=(side_mm * _MM,) * 3)


def _concave_cube(
    side_mm: float = 56.0, rim_mm: float = 27.4, depth_mm: float = 12.0
) -> trimesh.Trimesh:
    """A cube with a wide spherical cavity cut into the centre of each face.

    The study's object is "a cube with a hemispherical cavity in each face, so large that
    most of the surface is concave and only the regions around the corners stay flat".
    Dimensions and why:

    * side 56 mm: a large object for the hand, as in the study, that both fingertips
      reach at every orientation;
    * rim radius 27.4 mm, just under the half side (28 mm): each cavity's rim comes to
      0.6 mm of the face's edge midpoints, so a face keeps flat only its four corner
      patches (a quarter of its area) and no flat band along its edges, where opposite
      faces would be parallel and the convex law would find an easy equilibrium;
    * depth 12 mm (about a fifth of the side), as spherical caps (sphere radius
      (rim² + depth²) / (2 depth) = 37.3 mm): true hemispheres that wide would meet
      inside the cube; caps of this depth leave 0.8 mm of material between
      neighbouring cavities, so the solid stays whole.

    The cavities are icospheres subdivided until their edges are at most `FACET_MM`
    (5120 triangles at the default size, about 4° between neighbouring facet normals),
    fine enough that the done test (|f_n| < 0.1, about 6°) can be met at the bottoms of
    two opposite cavities. `concave_cube(rim_mm=19, depth_mm=19)` is the
    dimpled cube with 9 mm flat bands along every edge that hgjax used before.
    """
    half, rim, depth = side_mm * _MM / 2, rim_mm * _MM, depth_mm * _MM
    _require(0 < rim < half, "concave_cube: rim_mm must be between 0 and half of side_mm")
    _require(0 < depth <= rim, "concave_cube: depth_mm must be between 0 and rim_mm")
    radius = (rim**2 + depth**2) / (2 * depth)
    box = trimesh.creation.box(extents=(2 * half,) * 3)
    centres = [s * (half + radius - depth) * axis for axis in np.eye(3) for s in (1.0, -1.0)]
    # An icosahedron's edge is 1.05 radii; each subdivision halves it.
    levels = max(0, math.ceil(math.log2(1.05 * radius / (FACET_MM * _MM))))
    cavities = [
        trimesh.creation.icosphere(subdivisions=levels, radius=radius).apply_translation(c)
        for c in centres
    ]
    return trimesh.boolean.difference([box, *cavities], engine="manifold")


def _capped_cylinder(
    radius_mm: float = 22.0, length_mm: float = 60.0, depth_mm: float = 6.0, rim_mm: float = 22.5
) -> trimesh.Trimesh:
    """A cylinder along x whose +x end is a shallow spherical dish spanning the whole end.

    The study's object is "convex except one small concave region at one end, bounded by
    a sharp edge". Dimensions and why:

    * radius 22 mm, length 60 mm: the fingertips reach it at every orientation about y,
      and turning it moves the dish toward the +x fingertip (0–15°: the tip lands well
      inside the dish), onto the edge between dish and side (45°) and away (60–90°: both
      tips on the convex side);
    * depth 6 mm: a shallow dish (sphere radius 45 mm);
    * rim 22.5 mm, measured in the plane of the end: just wider than the cylinder, so
      the dish meets the side itself, 0.27 mm below the end plane, in a sharp edge —
      no flat annulus between dish and side (where a convex law would rest), and no
      faces coincident with the cylinder's edge for the boolean to split.

    The -x end is flat. `capped_cylinder(rim_mm=17)` is the earlier object with a flat
    annulus 5 mm wide between the dish and the side.
    """
    radius, length, depth, rim = radius_mm * _MM, length_mm * _MM, depth_mm * _MM, rim_mm * _MM
    _require(0 < depth <= rim, "capped_cylinder: depth_mm must be between 0 and rim_mm")
    _require(depth < length, "capped_cylinder: depth_mm must be less than length_mm")
    _require(rim < 2 * radius, "capped_cylinder: rim_mm must be less than twice radius_mm")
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
OBJECT_NAMES = tuple(_BUILDERS)
"""The built-in objects; the one registry that the sweep, the scene and the CLI read."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise UserError(message)


# --------------------------------------------------------------------------- resolving specs

_VARIANT = re.compile(r"([a-z_]+)\((.*)\)")


def builder_parameters(name: str) -> dict[str, float]:
    """The dimensions a built-in takes, with their defaults (mm)."""
    sig = inspect.signature(_BUILDERS[name])
    return {k: float(p.default) for k, p in sig.parameters.items()}


def parse_builtin(spec: str) -> tuple[str, dict[str, float]] | None:
    """A built-in spec as (name, dimensions), e.g. "concave_cube(rim_mm=25)" ->
    ("concave_cube", {"rim_mm": 25.0}); None when `spec` is no built-in nor a variant.

    Raises:
        UserError: a variant of a built-in with an unknown or non-numeric dimension.
    """
    if spec in _BUILDERS:
        return spec, {}
    match = _VARIANT.fullmatch(spec.replace(" ", ""))
    if not match or match[1] not in _BUILDERS:
        return None
    name, known = match[1], builder_parameters(match[1])
    dims = {}
    for part in filter(None, match[2].split(",")):
        key, eq, value = part.partition("=")
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise UserError(
                f"object {spec!r}: unknown dimension {key!r}: {hint}{name} takes "
                + ", ".join(f"{k} (default {v:g})" for k, v in known.items())
            )
        try:
            number = float(value) if eq else math.nan
        except ValueError:
            number = math.nan
        if not (math.isfinite(number) and number > 0):
            raise UserError(f"object {spec!r}: {key} must be a positive number of mm")
        dims[key] = number
    return name, dims


def canonical_spec(spec: str) -> str:
    """A built-in spec in one spelling: the name alone for the defaults, else
    "name(k=v,...)" with the dimensions in the builder's order and only those that
    differ from the defaults. A path is returned unchanged."""
    parsed = parse_builtin(spec)
    if parsed is None:
        return spec
    name, dims = parsed
    known = builder_parameters(name)
    changed = [f"{k}={dims[k]:g}" for k in known if k in dims and dims[k] != known[k]]
    return f"{name}({','.join(changed)})" if changed else name


def _is_path(spec: str) -> bool:
    """Whether `spec` names a file rather than a built-in object or a variant of one."""
    if _VARIANT.fullmatch(spec.replace(" ", "")) and not Path(spec).suffix:
        return False
    if spec in OBJECT_NAMES:
        return False
    return bool(Path(spec).suffix) or "/" in spec or os.sep in spec or Path(spec).exists()


def _unknown_name(spec: str) -> UserError:
    """The refusal for a name that is neither a built-in object nor a path."""
    close = difflib.get_close_matches(spec.partition("(")[0], OBJECT_NAMES, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return UserError(
        f"unknown object {spec!r}: {hint}valid names are {', '.join(OBJECT_NAMES)} "
        "(with dimensions, e.g. concave_cube(rim_mm=25)), "
        f"or give a path to an {'/'.join(s[1:].upper() for s in MESH_SUFFIXES)} file"
    )


def object_label(spec: str | os.PathLike) -> str:
    """Short label for an object spec: the built-in name (with its changed dimensions,
    `canonical_spec`), or the mesh file's stem.

    Raises:
        UserError: `spec` is neither a built-in name nor path-like.
    """
    spec = os.fspath(spec)
    if _is_path(spec):
        return Path(spec).stem
    if parse_builtin(spec) is None:
        raise _unknown_name(spec)
    return canonical_spec(spec)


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
    """Parse a mesh file (`load_object` centres it)."""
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


def _cache_path(source: str, scale: float) -> Path:
    """Cache file for one (source, scale, builder version); `source` pins the geometry."""
    key = json.dumps([source, repr(scale), BUILDER_VERSION])
    return cache_dir() / f"mesh-{hashlib.sha256(key.encode()).hexdigest()}.npz"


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
    """Write `mesh` atomically, so readers never see half a file."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, vertices=mesh.vertices, faces=mesh.faces)

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, write)
    except OSError as exc:
        # The cache only saves time; a read-only home must not stop a run.
        warnings.warn(f"hgjax: cannot write mesh cache {path}: {exc}", stacklevel=3)


# --------------------------------------------------------------------------- public API


def load_object(spec: str | os.PathLike, scale: float = 1.0) -> trimesh.Trimesh:
    """Build or load an object mesh, scaled about the origin, through the disk cache.

    Args:
        spec: one of `OBJECT_NAMES`, a variant of one with its dimensions in mm
            (`concave_cube(rim_mm=25,depth_mm=10)`), or a path to an STL/OBJ/PLY file.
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
    elif (parsed := parse_builtin(spec)) is not None:
        source = canonical_spec(spec)
        where = f"object {source!r}"
    else:
        raise _unknown_name(spec)

    cache = _cache_path(source, scale)
    cached = _read_cache(cache)
    if cached is not None:
        return cached

    mesh = _parse_file(path, spec) if is_path else _built(parsed[0], **parsed[1]).copy()
    mesh.apply_translation(-mesh.bounds.mean(axis=0))  # e.g. a dish cut below its end
    mesh.apply_scale(scale)
    _make_solid(mesh, where)
    _check_size(mesh, where)
    mesh = _from_arrays(mesh.vertices, mesh.faces)
    _write_cache(cache, mesh)
    return mesh


@functools.cache
def _built(name: str, **dims: float) -> trimesh.Trimesh:
    """A built-in's mesh before it is scaled, built once a process: a sweep's object at
    several scales (the study's concave cube at three) repeats no boolean. Callers scale
    a copy, so each scale's mesh is the one its own build would give, bit for bit."""
    return _BUILDERS[name](**dims)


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
