"""Pictures of one trial: where each fingertip went, probe by probe, and how the grasp
search's residuals fell or did not.

`trial_figure` draws one trial of a run (`replay.Replay`): the hand at the final grasp
rendered by MuJoCo from either side (images from `hgjax.render`); the object as each
fingertip sees it (world frame, from +x for the right finger and from −x for the left,
orthographic, the mesh shaded), with that fingertip's path of contacts coloured by the
finger's state (convex law, concave law, recovery) and its final contact with the
normal; and beside them the net force and moment residuals against probe number with
the done thresholds, over a strip of each finger's state (`animation` draws the same
search frame by frame). Figures are bare `Figure`s on the Agg canvas (`figures`).
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator

from hgjax.analysis.figures import DPI
from hgjax.analysis.replay import Replay, mismatch
from hgjax.names import Phase, controller_label

FIGSIZE = (16.0, 5.6)
"""Inches: 1920 x 672 pixels at the figures' 120 DPI, for every trial."""
STATES = {"convex law": "#E69F00", "concave law": "#0072B2", "recovery": "#CC79A7"}
"""Okabe–Ito colours of a finger's state, as the record shows it (`state_index`)."""
FINAL = "#D55E00"  # the final contacts and normals (vermillion, as in the rendered view)
THRESHOLD = "#009E73"
MESH_RGB = np.array([0.80, 0.82, 0.86])
_LIGHT = np.array([0.8, -0.35, 0.5])  # toward the light, viewer's frame (x toward it)
_MM = 1e3
_NORMAL_MM = 8.0
ZOOM = 0.25
"""A view magnifies a fingertip's path that spans less than this share of its width."""
_FLOOR = 100.0
"""Residuals are drawn on log axes down to their threshold / this; smaller values sit on
that floor, labelled ≤."""


def state_index(phase: np.ndarray) -> np.ndarray:
    """Each record entry's state (P, k) for the colours: 0 convex law, 1 concave law,
    2 recovery (LOST too); an ended finger (DONE, TIMEOUT) keeps its state before."""
    phase = np.asarray(phase)
    known = [phase == Phase.CONVEX, phase == Phase.CONCAVE, phase >= Phase.RECOVER]
    state = np.select(known, [0, 1, 2], 0)
    ended = (phase == Phase.DONE) | (phase == Phase.TIMEOUT)
    for p in range(1, len(state)):
        state[p] = np.where(ended[p], state[p - 1], state[p])
    return state


def describe(r: Replay) -> str:
    """The trial in one line: id, experiment, object, controller, factors, outcome."""
    row = r.row
    scale = f" ×{row['scale']:g}" if row["scale"] != 1 else ""
    orient, perturb = row.get("orientation_deg"), row.get("perturb_deg")
    pose = "" if orient is None or math.isnan(orient) else f", {orient:g}°"
    if perturb is not None and not math.isnan(perturb) and perturb:
        pose += f" ({perturb:+.1f}°)" if pose else f", {perturb:+.1f}°"
    return (
        f"trial {r.trial_id}, experiment {row['experiment']}: {row['object']}{scale}, "
        f"{controller_label(row['controller'])}, step {row['step_size_mm']:g} mm{pose} — "
        f"{row['outcome']} after {int(row['n_probes'])} probes, {row['time_s']:.0f} s"
    )


def trial_figure(r: Replay, mesh, views=(), note: str | None = None) -> Figure:
    """The figure of one trial (module docstring).

    Args:
      r: the trial's record.
      mesh: the object (trimesh, its own frame, m); posed here by the row's pose.
      views: rendered views (H, W, 3) uint8, from the left finger's side, then the right's.
      note: why there is no rendered view (written in its place) when `views` is empty.
    """
    fig = canvas(FIGSIZE, DPI)
    grid = fig.add_gridspec(
        3,
        5,
        width_ratios=[1.0, 1.0, 1.0, 0.1, 1.25],
        height_ratios=[1.0, 1.0, 0.32],
        left=0.015,
        right=0.985,
        top=0.85,
        bottom=0.15,
        wspace=0.2,
        hspace=0.12,
    )
    _rendered(fig, grid[:, 0], views, note)
    world = posed(mesh, r.row)
    extent = view_extent(world, r)
    for i, side in enumerate((1, -1)):
        ax = fig.add_subplot(grid[:, 1 + i])
        draw_mesh(ax, world, side)
        style_view(ax, side, extent)
        FingerPath(ax, r, i, side).update()
        _zoom(ax, world, r, i, side, extent)
    residuals = (fig.add_subplot(grid[j, 4]) for j in range(2))
    Residuals(*residuals, r, "residuals (log scale) and each finger's state").update()
    draw_states(fig.add_subplot(grid[2, 4]), r)
    fig.suptitle(describe(r), fontsize=12, x=0.015, ha="left", y=0.975)
    source = "from the run's records" if r.recorded else "simulated again from its inputs"
    differs = mismatch(r)
    same = "the same outcome, probes and final contacts as the run"
    sub = f"Probe by probe, {source}: " + (f"the replay differs ({differs})" if differs else same)
    fig.text(0.015, 0.915, sub, fontsize=9.5, color="#B00000" if differs else "0.3")
    handles = _legend()
    fig.legend(handles=handles, loc="lower center", ncols=len(handles), fontsize=9.5, frameon=False)
    return fig


def canvas(size: tuple[float, float], dpi: float) -> Figure:
    """A bare figure of `size` inches on the Agg canvas, laid out by hand."""
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def posed(mesh, row):
    """The object's mesh in the world frame of the row's pose (a copy)."""
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_quat([row["quat_x"], row["quat_y"], row["quat_z"], row["quat_w"]])
    world = mesh.copy()
    world.vertices = rotation.apply(mesh.vertices) + [row["pos_x"], row["pos_y"], row["pos_z"]]
    return world


def _project(points, side: int) -> np.ndarray:
    """World points (..., 3) seen from side·x, in mm: right = side·y, up = z."""
    points = np.asarray(points)
    return np.stack([side * points[..., 1], points[..., 2]], axis=-1) * _MM


def view_extent(world, r: Replay) -> tuple[float, float, float]:
    """One square window for both views, (centre y, centre z, half width) in mm: the
    object, every contact and the final normals' arrows, padded."""
    tips = r.x[-1] + _NORMAL_MM / _MM * r.n[-1]
    pts = np.concatenate([world.vertices, r.x.reshape(-1, 3), tips])[:, 1:] * _MM
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return *(0.5 * (hi + lo)), 0.56 * float(np.max(hi - lo)) + 2.0


def view_window(side: int, extent) -> tuple[float, float, float, float]:
    cy, cz, half = extent
    return side * cy - half, side * cy + half, cz - half, cz + half


def draw_mesh(ax, world, side: int) -> None:
    """The faces of `world` turned toward the viewer at side·x, far to near, lit from the
    viewer's upper left (Lambert, with ambient light)."""
    normals = world.face_normals
    facing = side * normals[:, 0] > 1e-6
    tri = world.triangles[facing]
    order = np.argsort(side * tri[:, :, 0].mean(axis=1))  # far first
    n = normals[facing][order] * [side, side, 1]  # in the viewer's frame
    shade = 0.45 + 0.55 * np.clip(n @ (_LIGHT / np.linalg.norm(_LIGHT)), 0, 1)
    colours = np.clip(MESH_RGB * shade[:, None], 0, 1)
    ax.add_collection(
        PolyCollection(
            _project(tri[order], side),
            facecolors=colours,
            edgecolors=colours,  # hides the hairline seams between faces
            linewidths=0.3,
            zorder=1,
        )
    )


class FingerPath:
    """One finger's contacts in a view, up to a record entry (`update`): each move
    coloured by the state that made it, failed probes as crosses, the first touch as a
    ring, the latest contact with its normal."""

    def __init__(self, ax, r: Replay, finger: int, side: int):
        self.uv = _project(r.x[:, finger], side)
        self.tips = self.uv + _NORMAL_MM * _project(r.n[:, finger], side) / _MM
        state = state_index(r.phase)[:, finger]
        self.colours = np.array(list(STATES.values()))[state]
        self.failed = state == 2
        self.moves = LineCollection([], linewidths=1.6, zorder=3)
        ax.add_collection(self.moves)
        self.dots = ax.scatter([], [], s=7, zorder=4, linewidths=0)
        self.crosses = ax.scatter([], [], s=28, marker="x", c=STATES["recovery"], zorder=5)
        ax.scatter(*self.uv[0], s=70, facecolors="white", edgecolors="black", lw=1.4, zorder=6)
        arrow = {"arrowstyle": "-|>", "color": FINAL, "lw": 1.8, "shrinkA": 0, "shrinkB": 0}
        self.normal = ax.annotate("", self.tips[0], self.uv[0], arrowprops=arrow, zorder=7)
        self.final = ax.scatter(*self.uv[0], s=60, c=FINAL, edgecolors="black", lw=0.8, zorder=8)

    def update(self, upto: int | None = None) -> None:
        end = len(self.uv) if upto is None else upto + 1
        uv, colours = self.uv[:end], self.colours[:end]
        self.moves.set_segments(np.stack([uv[:-1], uv[1:]], axis=1))
        self.moves.set_colors(colours[:-1])
        self.dots.set_offsets(uv[1:].reshape(-1, 2))
        self.dots.set_facecolors(colours[1:])
        self.crosses.set_offsets(uv[1:][self.failed[1:end]].reshape(-1, 2))
        self.normal.xy, self.normal.xyann = self.tips[end - 1], uv[-1]
        self.final.set_offsets(uv[-1:])


def _zoom(ax, world, r: Replay, finger: int, side: int, extent) -> None:
    """A magnified inset of the path where it spans less than `ZOOM` of the view, in the
    corner farthest from it."""
    uv = _project(r.x[:, finger], side)
    span = float(np.max(np.ptp(uv, axis=0)))
    half = extent[2]
    if span >= ZOOM * 2 * half:
        return
    centre = 0.5 * (uv.min(axis=0) + uv.max(axis=0))
    reach = max(0.6 * span, 2.5 + 1.2 * _NORMAL_MM / 2)  # mm: the path and its normal
    x0, x1, y0, y1 = view_window(side, extent)
    right, top = centre[0] < 0.5 * (x0 + x1), centre[1] < 0.5 * (y0 + y1)
    box = (0.59 if right else 0.02, 0.59 if top else 0.02, 0.39, 0.39)
    inset = ax.inset_axes(box)
    draw_mesh(inset, world, side)
    FingerPath(inset, r, finger, side).update()
    inset.set(xlim=(centre[0] - reach, centre[0] + reach), aspect="equal", xticks=[], yticks=[])
    inset.set_ylim(centre[1] - reach, centre[1] + reach)
    where = "top" if top else "bottom"
    label = f"×{half / reach:.0f}: {2 * reach:.0f} mm across"
    inset.text(
        0.5,
        0.97 if top else 0.03,
        label,
        transform=inset.transAxes,
        fontsize=7.5,
        ha="center",
        va=where,
        bbox={"facecolor": "white", "alpha": 0.8, "pad": 1, "edgecolor": "none"},
    )
    ax.indicate_inset_zoom(inset, edgecolor="0.3")


def style_view(ax, side: int, extent) -> None:
    x0, x1, y0, y1 = view_window(side, extent)
    ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal")
    name, sign = ("right", "+") if side > 0 else ("left", "−")
    ax.set_title(f"{name} fingertip, seen from {sign}x", fontsize=10.5)
    ax.set_xlabel(f"{'' if side > 0 else '−'}y (mm)", fontsize=9)
    ax.set_ylabel("z (mm)", fontsize=9, labelpad=1)
    ax.tick_params(labelsize=8)
    ax.grid(True, alpha=0.2, zorder=0)


def _rendered(fig, cell, views, note) -> None:
    if not views:
        ax = fig.add_subplot(cell)
        ax.set_axis_off()
        why = f"no rendered view: {note or 'not asked for'}"
        text = "\n".join(textwrap.wrap(why, 40, break_on_hyphens=False))
        ax.text(
            0.5,
            0.5,
            text,
            ha="center",
            va="center",
            fontsize=9,
            color="0.35",
            transform=ax.transAxes,
        )
        return
    sub = cell.subgridspec(len(views), 1, hspace=0.08)
    titles = ["the final grasp (MuJoCo), left finger's side", "right finger's side"]
    for i, image in enumerate(views):
        ax = fig.add_subplot(sub[i])
        ax.imshow(image, interpolation="antialiased")
        ax.set_axis_off()
        ax.set_title(titles[min(i, 1)], fontsize=10.5 if i == 0 else 9.5, pad=3)


class Residuals:
    """|f_n| and |m_n| (mm) against probe number up to a record entry (`update`), on
    log axes, with the done thresholds τ_f and τ_m."""

    def __init__(self, ax_f, ax_m, r: Replay, title: str = "residuals (log scale)"):
        p = r.params
        self.curves = []
        for ax, values, tau, label, unit in (
            (ax_f, r.force, p.tau_f, "|net force|", ""),
            (ax_m, r.moment * _MM, p.tau_m * _MM, "|net moment| (mm)", " mm"),
        ):
            floor = tau / _FLOOR
            (line,) = ax.plot([], [], color="0.15", lw=1.2)
            self.curves.append((line, np.maximum(values, floor)))
            ax.axhline(tau, color=THRESHOLD, ls="--", lw=1.3)
            ax.set_ylim(floor / 1.3, max(float(values.max()), tau) * 2.5)
            ax.set_yscale("log")
            ax.set_xlim(-0.5, max(len(r.x) - 1, 1) + 0.5)
            ax.yaxis.set_major_locator(LogLocator(numticks=6))
            ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0), numticks=12))
            ax.yaxis.set_major_formatter(FuncFormatter(floor_labels(floor)))
            ax.set_ylabel(f"{label}\ndone below {tau:g}{unit}", fontsize=9)
            ax.grid(True, alpha=0.25)
            ax.tick_params(labelsize=8, labelbottom=False)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax_f.set_title(title, fontsize=10.5)

    def update(self, upto: int | None = None) -> None:
        for line, values in self.curves:
            end = len(values) if upto is None else upto + 1
            line.set_data(np.arange(end), values[:end])


def floor_labels(floor: float):
    """A log axis's tick labels, the floor written as '≤ floor'."""

    def label(value, _):
        text = f"{value:g}"
        return f"≤{text}" if math.isclose(value, floor, rel_tol=1e-6) else text

    return label


def draw_states(ax, r: Replay) -> None:
    """One row of cells per finger (right above left), coloured by its state per probe."""
    state = state_index(r.phase).T  # (k, P)
    colours = np.array([hex_rgb(c) for c in STATES.values()]) / 255
    ax.imshow(
        colours[state],
        aspect="auto",
        interpolation="nearest",
        extent=(-0.5, len(r.x) - 0.5, len(state) - 0.5, -0.5),
    )
    ax.set_yticks(range(len(state)), ["right", "left"][: len(state)], fontsize=8)
    ax.set_xlim(-0.5, max(len(r.x) - 1, 1) + 0.5)
    ax.set_xlabel("probe (0: the first touch)", fontsize=9)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.tick_params(labelsize=8)


def hex_rgb(colour: str) -> np.ndarray:
    """'#RRGGBB' as uint8 (3,)."""
    return np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)], np.uint8)


def _legend() -> list:
    handles = [Line2D([], [], color=c, lw=2.2, label=s) for s, c in STATES.items()]
    return handles + [
        Line2D([], [], ls="none", marker="x", color=STATES["recovery"], label="failed probe"),
        Line2D([], [], ls="none", marker="o", mfc="white", mec="black", label="first touch"),
        Line2D([], [], ls="none", marker="o", mfc=FINAL, mec="black", label="final contact"),
        Line2D([], [], color=FINAL, lw=1.8, label=f"its normal ({_NORMAL_MM:g} mm)"),
        Line2D([], [], color=THRESHOLD, ls="--", lw=1.3, label="done threshold"),
    ]
