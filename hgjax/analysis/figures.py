"""Figures of a sweep: one PNG per figure, readable without the report's text.

Figures are drawn on bare `matplotlib.figure.Figure` objects with the Agg canvas, not
through pyplot, so no global figure state leaks between calls or threads. Colours are
the Okabe–Ito palette and viridis, both safe for colour-blind readers.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg
from matplotlib.cbook import boxplot_stats
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.transforms import Bbox, IdentityTransform
from PIL import Image
from statsmodels.stats.proportion import proportion_confint

from hgjax import profile
from hgjax.analysis.stats import body_labels, controllers_in, has_orientation
from hgjax.files import atomic_write
from hgjax.names import CONVEX, SWITCHING, controller_label

DPI = 120
PNG_LEVEL = 3
"""zlib level of the PNGs (Pillow's default is 6). Saved as RGB, without matplotlib's
alpha channel (the figures are opaque): on the study's 16 figures the encoding took
half the time of RGBA at level 6, for files about as large."""
# Okabe–Ito: orange and blue stay distinct under every common colour-vision deficiency.
COLOURS = {CONVEX: "#E69F00", SWITCHING: "#0072B2"}
EXTRA_COLOURS = ["#009E73", "#CC79A7", "#D55E00", "#56B4E9"]
MARKERS = ["o", "s", "^", "D", "v"]
LINESTYLES = ["-", "--", ":", "-."]


def figure_jobs(df: pd.DataFrame, out_dir: str | os.PathLike) -> list[tuple]:
    """Every figure of every experiment, as `draw` arguments (kind, trials, experiment,
    path), the experiments in sorted order.

    Per experiment: `<experiment>_success.png` (success vs step size), for experiments
    with an orientation factor `<experiment>_success_map.png` (orientation × step size
    heatmaps), and `<experiment>_time.png` (running-time boxes).
    """
    out = Path(out_dir)
    jobs = []
    for exp, g in df.groupby("experiment", sort=True):
        g = g.assign(body=body_labels(g), success=g["success"].astype(bool))
        stem = figure_stem(str(exp))
        kinds = ["success"] + (["success_map"] if has_orientation(g) else []) + ["time"]
        jobs += [(kind, g, str(exp), out / f"{stem}_{kind}.png") for kind in kinds]
    return jobs


def draw(kind: str, g: pd.DataFrame, exp: str, path: Path, kept: dict | None = None) -> Path:
    """Draw and save one figure of `figure_jobs`; returns its path.

    `kept` (a dict the caller holds across the jobs of one report, `_panels`) lets a
    figure reuse the one drawn before it in the same layout, as write_report does."""
    make = {"success": success_figure, "success_map": success_map_figure, "time": time_figure}
    with profile.part(f"report/figures/{kind}"):
        return save(make[kind](g, exp, kept), path)


def draw_all(jobs: list[tuple]) -> list[Path]:
    """Draw `figure_jobs`' `jobs` in turn, each reusing a figure of its layout drawn
    before it (`_panels`); their paths, in order. One worker's share of a report."""
    kept: dict = {}
    return [draw(*job, kept) for job in jobs]


def shares(jobs: list[tuple], n: int) -> list[list[tuple]]:
    """`jobs` cut into at most `n` shares of nearly equal count, each a run of the jobs
    sorted by kind (stable), so a share draws few layouts afresh (`_panels`)."""
    ordered = sorted(jobs, key=lambda job: job[0])
    n = max(1, min(n, len(ordered)))
    bounds = [round(i * len(ordered) / n) for i in range(n + 1)]
    return [ordered[a:b] for a, b in zip(bounds, bounds[1:], strict=False) if b > a]


def figure_stem(experiment: str) -> str:
    """Experiment id made safe as a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", experiment)


def colour(controller: str, controllers: list[str]) -> str:
    """Fixed colour for the study's controllers, palette order for any other."""
    if controller in COLOURS:
        return COLOURS[controller]
    others = [c for c in controllers if c not in COLOURS]
    return EXTRA_COLOURS[others.index(controller) % len(EXTRA_COLOURS)]


def success_figure(g: pd.DataFrame, exp: str, kept: dict | None = None) -> Figure:
    """Success rate vs step size, one line per controller (× object), with 95% CIs.

    Orientations are pooled; the success map shows them apart.
    """
    fig, axes = _panels(kept, "success", 7.5, 4.8, Margins(top=0.7))
    ax = axes[0, 0]
    ctrls = controllers_in(g)
    bodies = sorted(g["body"].unique())
    for bi, body in enumerate(bodies):
        for c in ctrls:
            sub = g[(g["body"] == body) & (g["controller"] == c)]
            if sub.empty:
                continue
            agg = sub.groupby("step_size_mm")["success"].agg(["sum", "size"])
            rate = agg["sum"] / agg["size"]
            lo, hi = proportion_confint(agg["sum"], agg["size"], method="wilson")
            label = controller_label(c) + (f" — {body}" if len(bodies) > 1 else "")
            col = colour(c, ctrls)
            ax.plot(
                agg.index,
                100 * rate,
                color=col,
                marker=MARKERS[bi % len(MARKERS)],
                linestyle=LINESTYLES[bi % len(LINESTYLES)],
                label=label,
                linewidth=1.8,
            )
            ax.fill_between(
                agg.index, 100 * lo, 100 * hi, color=col, alpha=0.15 / len(bodies), linewidth=0
            )
    ax.set_ylim(-3, 103)
    steps = np.sort(g["step_size_mm"].unique())
    if len(steps) <= 12:  # tick the swept values themselves while they stay legible
        ax.set_xticks(steps, [f"{s:g}" for s in steps])
    ax.set_xlabel("step size (mm)")
    ax.set_ylabel("success rate (%)")
    pooled = " (orientations pooled)" if has_orientation(g) else ""
    ax.set_title(f"{exp}: success rate vs step size{pooled}\nshaded: 95% Wilson interval")
    ax.grid(True, alpha=0.3)
    ax.legend(title="controller", fontsize=9, loc="best")
    return fig


def success_map_figure(g: pd.DataFrame, exp: str, kept: dict | None = None) -> Figure:
    """Heatmaps of success rate over orientation × step size.

    One panel per controller; one row of panels per object (scale) when there are
    several, as in the `size` experiment. Each cell is annotated with its percentage.
    """
    ctrls = controllers_in(g)
    bodies = sorted(g["body"].unique())
    steps = np.sort(g["step_size_mm"].unique())
    orients = np.sort(g["orientation_deg"].dropna().unique())
    margins = Margins(right=1.2, top=0.65, wgap=0.25, hgap=0.45)
    fig, axes = _panels(
        kept,
        "success_map",
        max(5.5, 0.55 * len(steps) + 1.5) * len(ctrls) + 1.0,
        max(3.0, 0.42 * len(orients) + 1.6) * len(bodies) + 0.6,
        margins,
        len(bodies),
        len(ctrls),
        sharex=True,
        sharey=True,
    )
    image = None
    for bi, body in enumerate(bodies):
        for ci, c in enumerate(ctrls):
            ax = axes[bi, ci]
            sub = g[(g["body"] == body) & (g["controller"] == c)]
            rate = (
                sub.groupby(["orientation_deg", "step_size_mm"])["success"]
                .mean()
                .unstack()
                .reindex(index=orients, columns=steps)
            )
            image = ax.imshow(
                100 * rate.to_numpy(),
                vmin=0,
                vmax=100,
                cmap="viridis",
                aspect="auto",
                origin="lower",
            )
            # Dark text on the bright end of viridis, light on the dark end.
            cells = [(j, i, v) for (i, j), v in np.ndenumerate(rate.to_numpy()) if np.isfinite(v)]
            ax.add_artist(
                CellLabels(
                    [(j, i) for j, i, _ in cells],
                    [f"{100 * v:.0f}" for _, _, v in cells],
                    ["black" if v > 0.6 else "white" for _, _, v in cells],
                    fontsize=7,
                )
            )
            ax.set_xticks(range(len(steps)), [f"{s:g}" for s in steps], fontsize=8)
            ax.set_yticks(range(len(orients)), [f"{o:g}" for o in orients], fontsize=8)
            title = controller_label(c) + (f" — {body}" if len(bodies) > 1 else "")
            ax.set_title(title, fontsize=10)
            if bi == len(bodies) - 1:
                ax.set_xlabel("step size (mm)")
            if ci == 0:
                ax.set_ylabel("orientation (°)")
    fig.suptitle(f"{exp}: success rate (%) by orientation and step size")
    if len(fig.axes) == axes.size:  # a kept figure has its colour bar (0-100%, viridis)
        bar = fig.colorbar(image, cax=margins.colorbar_axes(fig))
        bar.set_label("success rate (%)")
    return fig


def time_figure(g: pd.DataFrame, exp: str, kept: dict | None = None) -> Figure:
    """Box plots of the running time of successful trials per step size.

    Controllers side by side; one panel per object when there are several. Failures
    are left out: most stop at the timeout, and drawn in they would flatten every box
    against it (the success figures show how many there were).
    """
    ctrls = controllers_in(g)
    bodies = sorted(g["body"].unique())
    steps = np.sort(g["step_size_mm"].unique())
    fig, axes = _panels(
        kept,
        "time",
        max(7.5, 0.6 * len(steps) * len(ctrls) + 1.5),
        3.8 * len(bodies) + 0.6,
        Margins(top=0.65 if len(bodies) > 1 else 0.45, hgap=0.45),
        len(bodies),
        sharex=True,
    )
    axes = axes[:, 0]
    width = 0.8 / len(ctrls)
    for ax, body in zip(axes, bodies, strict=True):
        drawn = False
        for ci, c in enumerate(ctrls):
            sub = g[(g["body"] == body) & (g["controller"] == c) & g["success"]]
            # Each step's times from one grouping (in the rows' order, as a selection
            # per step gave them), not a selection per step.
            times = {s: t.dropna().to_numpy() for s, t in sub.groupby("step_size_mm")["time_s"]}
            data, pos = [], []
            for si, s in enumerate(steps):
                t = times.get(s, np.empty(0))
                if t.size:
                    data.append(t)
                    pos.append(si - 0.4 + width * (ci + 0.5))
            if not data:
                continue
            drawn = True
            _boxes(ax, data, pos, width * 0.85, colour(c, ctrls))
        if not drawn:
            ax.text(0.5, 0.5, "no successful trial", transform=ax.transAxes, ha="center")
            ax.set_yticks([])
        ax.set_xticks(range(len(steps)), [f"{s:g}" for s in steps])
        ax.set_xlim(-0.6, len(steps) - 0.4)
        ax.set_ylabel("running time (simulated s)")
        ax.grid(True, axis="y", alpha=0.3)
        if len(bodies) > 1:
            ax.set_title(body, fontsize=10)
    axes[-1].set_xlabel("step size (mm)")
    handles = [
        Patch(facecolor=colour(c, ctrls), alpha=0.75, label=controller_label(c)) for c in ctrls
    ]
    axes[0].legend(handles=handles, title="controller", fontsize=9, loc="best")
    fig.suptitle(f"{exp}: running time of successful trials (failures left out)")
    return fig


def _boxes(ax, data: list[np.ndarray], positions: list[float], width: float, col: str) -> None:
    """Tukey box plots, as `Axes.boxplot` draws them (quartiles, whiskers to the furthest
    point within 1.5 IQR, the points beyond), in three artists for all the boxes.

    `Axes.boxplot` makes six or more artists per box; on the study's running-time figures
    those were half of their drawing time.
    """
    stats = boxplot_stats(data, whis=1.5)
    half = width / 2
    rects = [
        [(x - half, b["q1"]), (x + half, b["q1"]), (x + half, b["q3"]), (x - half, b["q3"])]
        for x, b in zip(positions, stats, strict=True)
    ]
    ax.add_collection(
        PolyCollection(rects, facecolors=col, edgecolors="black", alpha=0.75, linewidths=1.0)
    )
    # Whiskers, caps and medians: one line, its segments apart by NaN (a legend placed
    # "best" avoids a line's points, not a LineCollection's).
    segments = []
    for x, b in zip(positions, stats, strict=True):
        segments += [[(x, b["q1"]), (x, b["whislo"])], [(x, b["q3"]), (x, b["whishi"])]]
        segments += [[(x - half / 2, y), (x + half / 2, y)] for y in (b["whislo"], b["whishi"])]
        segments.append([(x - half, b["med"]), (x + half, b["med"])])
    xy = np.array([p for seg in segments for p in (*seg, (np.nan, np.nan))])
    ax.plot(xy[:, 0], xy[:, 1], color="black", linewidth=1.0)
    fliers = [(x, y) for x, b in zip(positions, stats, strict=True) for y in b["fliers"]]
    if fliers:
        fx, fy = zip(*fliers, strict=True)
        ax.plot(fx, fy, linestyle="none", marker=".", markersize=3, markeredgecolor=col,
                markerfacecolor="none")  # fmt: skip
    ax.autoscale_view()


_STAMPS: dict[tuple, tuple[np.ndarray, tuple[int, int]]] = {}
"""`CellLabels`' images, by text, colour, dpi and the `Text` keywords: the same for
every figure (0 to 100 in two colours at most, on the success maps), so kept for all."""


class CellLabels(Artist):
    """Short texts centred on points of an axes, as `Axes.text(x, y, s, ha="center",
    va="center")` draws them, in one artist: each distinct (text, colour) is drawn once,
    by matplotlib's own `Text`, into a small image, which is then stamped at each of its
    points, to the nearest pixel.

    The success maps' 700 cell labels were half of their figures' time as `Text`
    artists (each laid out and rendered glyph by glyph); they have some 60 distinct
    values. A renderer other than Agg's draws each as a `Text`.
    """

    def __init__(self, xy, texts, colours, **text_kw):
        super().__init__()
        self.set_zorder(Text.zorder)
        self._cells = list(zip(xy, texts, colours, strict=True))
        self._kw = text_kw

    def _text(self, xy, s, colour, transform) -> Text:
        text = Text(*xy, s, color=colour, ha="center", va="center", **self._kw)
        text.set_transform(transform)
        text.set_figure(self.get_figure(root=True))
        return text

    def draw(self, renderer) -> None:
        if not self.get_visible():
            return
        if not isinstance(renderer, RendererAgg):
            for xy, s, colour in self._cells:
                self._text(xy, s, colour, self.axes.transData).draw(renderer)
            return
        at = self.axes.transData.transform([xy for xy, _, _ in self._cells])
        style = (renderer.dpi, *sorted(self._kw.items()))
        for (x, y), (_, s, colour) in zip(at, self._cells, strict=True):
            key = (s, colour, style)
            if key not in _STAMPS:
                _STAMPS[key] = self._stamp(renderer, s, colour)
            image, (cx, cy) = _STAMPS[key]
            gc = renderer.new_gc()
            renderer.draw_image(gc, round(x) - cx, round(y) - cy, image)
            gc.restore()
        self.stale = False

    def _stamp(self, renderer, s: str, colour: str) -> tuple[np.ndarray, tuple[int, int]]:
        """The text drawn on a transparent image, and the pixel of that image at which
        it is centred (from the image's lower left)."""
        box = self._text((0, 0), s, colour, IdentityTransform()).get_window_extent(renderer)
        pad = 2
        cx, cy = pad + math.ceil(-box.x0), pad + math.ceil(-box.y0)
        width, height = cx + math.ceil(box.x1) + pad, cy + math.ceil(box.y1) + pad
        canvas = RendererAgg(width, height, renderer.dpi)
        self._text((cx, cy), s, colour, IdentityTransform()).draw(canvas)
        # draw_image puts an image's first row at the bottom; the buffer's is its top.
        return np.asarray(canvas.buffer_rgba())[::-1].copy(), (cx, cy)


class Margins(NamedTuple):
    """A figure's fixed layout, in inches: room for tick labels, axis labels and titles
    around the grid of panels, and between its panels.

    Fixed margins instead of matplotlib's constrained layout, which measures every text
    of the figure twice per draw: on the study's report that was a third of the figures'
    time, and these figures' texts are of known sizes.
    """

    left: float = 0.8  # the y tick labels and the y label
    right: float = 0.2
    bottom: float = 0.6  # the x tick labels and the x label
    top: float = 0.45  # one title line (0.25 more per further line or panel title)
    wgap: float = 0.3  # between panels side by side
    hgap: float = 0.3  # between panels one above the other (a panel title needs 0.45)

    def fractions(self, width: float, height: float, rows: int, cols: int) -> dict:
        """`Figure.subplots_adjust`'s arguments for a `rows` × `cols` grid of panels."""
        panel_w = (width - self.left - self.right - (cols - 1) * self.wgap) / cols
        panel_h = (height - self.bottom - self.top - (rows - 1) * self.hgap) / rows
        return {
            "left": self.left / width,
            "right": 1 - self.right / width,
            "bottom": self.bottom / height,
            "top": 1 - self.top / height,
            "wspace": self.wgap / panel_w,  # matplotlib's gaps: shares of a panel
            "hspace": self.hgap / panel_h,
        }

    def colorbar_axes(self, fig: Figure):
        """Axes for a colour bar in the right margin, as tall as the grid of panels."""
        width, height = fig.get_size_inches()
        box = (width - self.right + 0.25, self.bottom, 0.18, height - self.bottom - self.top)
        return fig.add_axes([box[0] / width, box[1] / height, box[2] / width, box[3] / height])


def _figure(
    width: float, height: float, margins: Margins | None = None, rows: int = 1, cols: int = 1
) -> Figure:
    """A bare Agg figure whose subplots will fill a `rows` × `cols` grid within `margins`."""
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(**(margins or Margins()).fractions(width, height, rows, cols))
    return fig


def _panels(
    kept: dict | None,
    kind: str,
    width: float,
    height: float,
    margins: Margins,
    rows: int = 1,
    cols: int = 1,
    **share,
) -> tuple[Figure, np.ndarray]:
    """A figure of `rows` × `cols` panels within `margins`, and its panels (2-D).

    Where `kept` holds a figure of the same kind and layout, drawn before, that one is
    returned with its panels emptied (`_empty`), and the new one is kept otherwise:
    making a figure's axes and their ticks was a third of the figures' time, and the
    study's 16 figures have 5 layouts. A figure drawn so is the one drawn afresh, pixel
    for pixel (tested).
    """
    key = (kind, width, height, margins, rows, cols, tuple(sorted(share.items())))
    if kept is not None and key in kept:
        fig, axes = kept[key]
        for ax in axes.flat:
            _empty(ax)
        return fig, axes
    fig = _figure(width, height, margins, rows, cols)
    # Titles at the panel's top: matplotlib would otherwise look, at every draw, for
    # ticks above the panel to lift them over (measuring every tick label of the
    # panel's y axis, a seventh of the figures' time), and these panels have none.
    with rc_context({"axes.titley": 1.0}):
        axes = fig.subplots(rows, cols, squeeze=False, **share)
    if kept is not None:
        kept[key] = (fig, axes)
    return fig, axes


def _empty(ax) -> None:
    """A panel as `Figure.subplots` made it, less its titles, labels and ticks' texts,
    which every figure here sets again: no data, legend or texts, limits and ticks
    found anew from the next data."""
    for artist in [*ax.lines, *ax.collections, *ax.images, *ax.texts, *ax.artists, *ax.patches]:
        artist.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    ax.set_prop_cycle(None)
    ax.set_xscale("linear")  # the default locators and formatters again
    ax.set_yscale("linear")
    ax.dataLim.set(Bbox.null())
    ax.set_autoscale_on(True)


def save(fig: Figure, path: Path) -> Path:
    """Save as a PNG of the figure's own resolution (every figure here is made at
    `DPI`), atomically: a reader never sees a half-written one."""
    fig.canvas.draw()
    # RGB by Pillow's convert from the canvas's own buffer: a third of the time of
    # numpy's copy of its first three channels (`Image.fromarray` of a strided view).
    size = fig.canvas.get_width_height()
    rgba = Image.frombuffer("RGBA", size, fig.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    rgb = rgba.convert("RGB")
    dpi = (fig.dpi, fig.dpi)
    return atomic_write(
        path, lambda tmp: rgb.save(tmp, format="png", compress_level=PNG_LEVEL, dpi=dpi)
    )
