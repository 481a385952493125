"""Cross-sections of an object through the rotation axis, as a paper draws its test objects.

The left panel is the plane z = 0, which holds both the rotation axis (world y) and the
finger-opposition axis (world x); the right one is the plane y = 0, in which the object
turns. The outline is coloured by the surface type of the faces the plane cuts.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, PathPatch
from matplotlib.path import Path as MplPath

from hgjax.analysis.figures import DPI, save
from hgjax.errors import UserError
from scenes.scene import OPEN_TIP

# Okabe–Ito, distinct under every common colour-vision deficiency; index = kind + 1.
KINDS = {"concave": "#0072B2", "flat": "#009E73", "convex": "#E69F00"}
FILL = "#DDDDDD"
CREASE_DEG = 30.0
"""A bend sharper than this between two faces is an edge between surfaces, not curvature
(the built-ins' curved surfaces bend by at most 6° a facet, their edges by 47° or more)."""
FLAT_EXTENTS = 4.0
"""A face whose radius of curvature exceeds this many object extents is drawn flat."""
FIGSIZE = (10.0, 4.4)
"""Inches, for every object: 1200 x 528 pixels at the figures' 120 DPI."""
# Room (inches) for titles, tick and axis labels and the legend; the side panel's least width.
_TOP, _BOTTOM, _LEFT, _GAP, _RIGHT, _SIDE_MIN = 0.95, 0.95, 0.75, 0.85, 0.2, 2.0
_ARROW = {"arrowstyle": "-|>", "color": "black", "linewidth": 1.4, "shrinkA": 0, "shrinkB": 0}
_MM = 1e3


def surface_kinds(mesh: trimesh.Trimesh) -> np.ndarray:
    """Surface type of every face: -1 concave, 0 flat, +1 convex (T,).

    A face's curvature is the mean, over its edges that are no crease, of the signed bend
    to the neighbour (convex +) over the distance between the two faces' centres measured
    across the edge. Edges of degenerate faces, whose normals mean nothing, are skipped.
    """
    adj, angle = mesh.face_adjacency, mesh.face_adjacency_angles
    ends = mesh.vertices[mesh.face_adjacency_edges]  # (E, 2, 3)
    along = ends[:, 1] - ends[:, 0]
    along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-300)
    offsets = mesh.triangles_center[adj] - ends[:, :1]  # (E, 2, 3)
    across = np.linalg.norm(np.cross(offsets, along[:, None]), axis=2).sum(axis=1)
    extent = float(mesh.extents.max())
    solid = mesh.area_faces[adj].min(axis=1) > 1e-10 * extent**2
    ok = solid & (angle < np.radians(CREASE_DEG)) & (across > 0)
    bend = np.where(mesh.face_adjacency_convex, 1.0, -1.0)[ok] * angle[ok] / across[ok]
    total = np.bincount(adj[ok].ravel(), np.repeat(bend, 2), minlength=len(mesh.faces))
    count = np.bincount(adj[ok].ravel(), minlength=len(mesh.faces))
    curvature = total / np.maximum(count, 1)
    flat = 1.0 / (FLAT_EXTENTS * extent)
    return np.where(curvature > flat, 1, np.where(curvature < -flat, -1, 0))


def section(mesh: trimesh.Trimesh, axis: int, face_kinds: np.ndarray):
    """The cut of `mesh` by the plane through the origin normal to world `axis`.

    Args:
        mesh: the object (metres).
        axis: 2 for the plane z = 0, 1 for y = 0.
        face_kinds: `surface_kinds(mesh)` (T,).

    Returns:
        loops: closed outlines in the plane's other two coordinates (mm), each (n, 2);
        segments: the outline's pieces (S, 2, 2) in mm, one per face the plane cuts;
        kinds: each piece's surface type (S,).
    """
    keep, normal = [i for i in range(3) if i != axis], np.eye(3)[axis]
    path = mesh.section(plane_origin=np.zeros(3), plane_normal=normal)
    if path is None:
        raise UserError("the object does not cross its centre plane; cannot draw a section")
    loops = [loop[:, keep] * _MM for loop in path.discrete]
    segments, faces = trimesh.intersections.mesh_plane(mesh, normal, np.zeros(3), return_faces=True)
    return loops, segments[:, :, keep] * _MM, face_kinds[faces]


def _solid(loops: list[np.ndarray]) -> MplPath:
    """The loops as one path, wound by nesting depth so holes stay empty under any fill rule."""
    rings = [MplPath(loop) for loop in loops]
    verts, codes = [], []
    for i, loop in enumerate(loops):
        depth = sum(r.contains_point(loop[0]) for j, r in enumerate(rings) if j != i)
        x, y = loop.T
        ccw = np.dot(x, np.roll(y, -1)) > np.dot(y, np.roll(x, -1))
        verts.append(loop if ccw == (depth % 2 == 0) else loop[::-1])
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(loop) - 2) + [MplPath.CLOSEPOLY]
    return MplPath(np.concatenate(verts), codes)


def _draw(ax, loops, segments, kinds) -> None:
    ax.add_patch(PathPatch(_solid(loops), facecolor=FILL, edgecolor="none", zorder=1))
    colours = np.array(list(KINDS.values()))[kinds + 1]
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=2.4, capstyle="round"))
    ax.tick_params(labelsize=8)
    ax.grid(True, alpha=0.25, zorder=0)


def _fingertip_arrows(ax, segments, start: float, height: float, pad: float) -> None:
    """Arrows from x = ±start along the line v = `height`, each to just short of the first
    outline it meets (or of the centre)."""
    crossing = segments[np.ptp(np.sign(segments[:, :, 1] - height), axis=1) > 0]
    (x0, v0), (x1, v1) = crossing[:, 0].T, crossing[:, 1].T
    x = np.append(x0 + (height - v0) / (v1 - v0) * (x1 - x0), 0.0)
    for sign in (1, -1):
        first = np.max(sign * x[sign * x < start])  # distance from the centre
        stop = sign * min(first + 0.4 * pad, start - 0.3 * pad)
        ax.annotate("", (stop, height), xytext=(sign * start, height), arrowprops=_ARROW)
        side = "right" if sign > 0 else "left"
        ax.text(sign * start, height + 0.3 * pad, "fingertip", ha=side, va="bottom", fontsize=9)


def section_figure(mesh: trimesh.Trimesh, label: str) -> Figure:
    """Two sections of `mesh` (metres, centred), in mm at one scale: plane z = 0 with the
    rotation axis and the fingertips' closing direction, and beside it plane y = 0 with the
    rotation axis as a point. The panels are placed by hand in a figure of fixed size,
    so every object and scale lays out alike."""
    tip_x, tip_y, tip_z = OPEN_TIP * _MM
    lo, hi = mesh.bounds * _MM
    pad = 0.12 * float(np.max(hi - lo))
    half = max(tip_x, hi[0], -lo[0]) + 2 * pad
    # (x0, x1, v0, v1) of each panel, v being y on the left and z on the right.
    limits = [
        (-half, half, lo[1] - pad, hi[1] + 2.5 * pad),
        (lo[0] - pad, hi[0] + pad, lo[2] - pad, hi[2] + 2.5 * pad),
    ]
    spans = [x1 - x0 for x0, x1, _, _ in limits]
    below, above = max(-lim[2] for lim in limits), max(lim[3] for lim in limits)
    width, height = FIGSIZE[0] - _LEFT - _GAP - _RIGHT, FIGSIZE[1] - _TOP - _BOTTOM
    inch = min(width / sum(spans), height / (below + above))  # inches per mm
    if spans[1] * inch < _SIDE_MIN:
        inch = min(inch, (width - _SIDE_MIN) / spans[0])
    slots = [spans[0] * inch, max(spans[1] * inch, _SIDE_MIN)]
    left = _LEFT + (width - sum(slots)) / 2
    origin = _BOTTOM + (height - (below + above) * inch) / 2 + below * inch  # v = 0 of both

    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    face_kinds = surface_kinds(mesh)
    axes = []
    for i, (x0, x1, v0, v1) in enumerate(limits):
        x = left + i * (slots[0] + _GAP) + (slots[i] - spans[i] * inch) / 2
        rect = np.array([x, origin + v0 * inch, spans[i] * inch, (v1 - v0) * inch])
        axes.append(fig.add_axes(rect / (FIGSIZE * 2)))
        axes[i].set(xlim=(x0, x1), ylim=(v0, v1), aspect="equal")
    ax, side = axes

    loops, segments, kinds = section(mesh, 2, face_kinds)
    _draw(ax, loops, segments, kinds)
    ax.axvline(0.0, color="black", linestyle="-.", linewidth=1.1, zorder=3)
    ax.text(
        0.03 * half,
        0.97,
        "rotation axis (y)",
        transform=ax.get_xaxis_transform(),
        va="top",
        fontsize=9,
    )
    _fingertip_arrows(ax, segments, tip_x, tip_y, pad)
    ax.set_xlabel("x: finger-opposition axis (mm)", fontsize=9)
    ax.set_ylabel("y (mm)", fontsize=9)
    ax.set_title(f"plane z = 0\n(fingers close {tip_z:g} mm above it)", fontsize=10)

    _draw(side, *section(mesh, 1, face_kinds))
    side.plot(0.0, 0.0, "o", markersize=10, markerfacecolor="white", markeredgecolor="black")
    side.plot(0.0, 0.0, "x", markersize=6, color="black")  # ⊗: x right, z up puts y inward
    side.annotate(
        "rotation axis\n(y, into the page)",
        (0.0, 0.0),
        xytext=(0.0, 0.98),
        textcoords=("data", "axes fraction"),
        ha="center",
        va="top",
        fontsize=8,
        arrowprops={"arrowstyle": "-", "linewidth": 0.6, "shrinkB": 6},
    )
    side.axhline(tip_z, color="black", linestyle=":", linewidth=1.2, zorder=3)
    side.set_xlabel("x (mm)", fontsize=9)
    side.set_ylabel("z (mm)", fontsize=9)
    side.set_title("plane y = 0\n(the object turns in it)", fontsize=10)

    handles = [
        Line2D([], [], color=c, linewidth=2.4, label=f"{k} surface") for k, c in KINDS.items()
    ]
    handles += [
        Patch(facecolor=FILL, label="solid"),
        Line2D([], [], color="black", linestyle=":", label=f"fingertip path (z = {tip_z:g} mm)"),
    ]
    fig.legend(handles=handles, loc="lower center", ncols=5, fontsize=9, frameon=False)
    fig.suptitle(f"{label}: cross-sections through the rotation axis", fontsize=11, y=0.985)
    return fig


def check_png_path(path: str | os.PathLike) -> Path:
    """`path` as a Path, refused unless it ends in .png and its folder exists."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise UserError(f"--section {path}: the file name must end in .png")
    if not path.parent.is_dir():
        raise UserError(f"--section {path}: folder {path.parent} does not exist")
    return path


def write_section(spec: str, path: str | os.PathLike, scale: float = 1.0) -> Path:
    """Draw the sections of object `spec` at `scale` and save them as a PNG, atomically."""
    from scenes.objects import load_object, object_label

    path = check_png_path(path)
    fig = section_figure(load_object(spec, scale), f"{object_label(spec)} (scale {scale:g})")
    try:
        return save(fig, path)
    except OSError as exc:
        raise UserError(f"--section {path}: cannot write it ({exc.strerror or exc})") from exc
