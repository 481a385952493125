"""Figures of a sweep: one PNG per figure, readable without the report's text.

Figures are drawn on bare `matplotlib.figure.Figure` objects with the Agg canvas, not
through pyplot, so no global figure state leaks between calls or threads. Colours are
the Okabe–Ito palette and viridis, both safe for colour-blind readers.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from statsmodels.stats.proportion import proportion_confint

from hgjax.analysis.stats import body_labels, controllers_in, has_orientation
from hgjax.files import atomic_write
from hgjax.names import CONVEX, SWITCHING, controller_label

DPI = 120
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


def draw(kind: str, g: pd.DataFrame, exp: str, path: Path) -> Path:
    """Draw and save one figure of `figure_jobs`; returns its path."""
    make = {"success": success_figure, "success_map": success_map_figure, "time": time_figure}
    return save(make[kind](g, exp), path)


def figure_stem(experiment: str) -> str:
    """Experiment id made safe as a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", experiment)


def colour(controller: str, controllers: list[str]) -> str:
    """Fixed colour for the study's controllers, palette order for any other."""
    if controller in COLOURS:
        return COLOURS[controller]
    others = [c for c in controllers if c not in COLOURS]
    return EXTRA_COLOURS[others.index(controller) % len(EXTRA_COLOURS)]


def success_figure(g: pd.DataFrame, exp: str) -> Figure:
    """Success rate vs step size, one line per controller (× object), with 95% CIs.

    Orientations are pooled; the success map shows them apart.
    """
    fig = _figure(7.5, 4.8)
    ax = fig.add_subplot()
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


def success_map_figure(g: pd.DataFrame, exp: str) -> Figure:
    """Heatmaps of success rate over orientation × step size.

    One panel per controller; one row of panels per object (scale) when there are
    several, as in the `size` experiment. Each cell is annotated with its percentage.
    """
    ctrls = controllers_in(g)
    bodies = sorted(g["body"].unique())
    steps = np.sort(g["step_size_mm"].unique())
    orients = np.sort(g["orientation_deg"].dropna().unique())
    fig = _figure(
        max(5.5, 0.55 * len(steps) + 1.5) * len(ctrls) + 1.0,
        max(3.0, 0.42 * len(orients) + 1.6) * len(bodies) + 0.6,
    )
    axes = fig.subplots(len(bodies), len(ctrls), squeeze=False, sharex=True, sharey=True)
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
            for (i, j), v in np.ndenumerate(rate.to_numpy()):
                if np.isfinite(v):
                    # Dark text on the bright end of viridis, light on the dark end.
                    ax.text(
                        j,
                        i,
                        f"{100 * v:.0f}",
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="black" if v > 0.6 else "white",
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
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9)
    bar.set_label("success rate (%)")
    return fig


def time_figure(g: pd.DataFrame, exp: str) -> Figure:
    """Box plots of the running time of successful trials per step size.

    Controllers side by side; one panel per object when there are several. Failures
    are left out: most stop at the timeout, and drawn in they would flatten every box
    against it (the success figures show how many there were).
    """
    ctrls = controllers_in(g)
    bodies = sorted(g["body"].unique())
    steps = np.sort(g["step_size_mm"].unique())
    fig = _figure(max(7.5, 0.6 * len(steps) * len(ctrls) + 1.5), 3.8 * len(bodies) + 0.6)
    axes = fig.subplots(len(bodies), 1, squeeze=False, sharex=True)[:, 0]
    width = 0.8 / len(ctrls)
    for ax, body in zip(axes, bodies, strict=True):
        drawn = False
        for ci, c in enumerate(ctrls):
            sub = g[(g["body"] == body) & (g["controller"] == c)]
            data, pos = [], []
            for si, s in enumerate(steps):
                ok = (sub["step_size_mm"] == s) & sub["success"]
                t = sub.loc[ok, "time_s"].dropna().to_numpy()
                if t.size:
                    data.append(t)
                    pos.append(si - 0.4 + width * (ci + 0.5))
            if not data:
                continue
            drawn = True
            col = colour(c, ctrls)
            ax.boxplot(
                data,
                positions=pos,
                widths=width * 0.85,
                patch_artist=True,
                boxprops={"facecolor": col, "alpha": 0.75},
                medianprops={"color": "black"},
                flierprops={"marker": ".", "markersize": 3, "markeredgecolor": col},
            )
        if not drawn:
            ax.text(0.5, 0.5, "no successful trial", transform=ax.transAxes, ha="center")
            ax.set_yticks([])
        ax.set_xticks(range(len(steps)), [f"{s:g}" for s in steps])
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


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Save as a PNG, atomically: a reader never sees a half-written one."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
