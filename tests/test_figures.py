"""The report's figures: the running-time boxes against matplotlib's own box plots, and
every text of every figure within the figure (its margins are fixed, not laid out)."""

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from test_report import synthetic_trials

from hgjax.analysis import figures
from hgjax.analysis.stats import body_labels


def _segments(xy: np.ndarray) -> list[tuple]:
    """A line's pieces between NaNs, each as rounded ((x0, y0), (x1, y1))."""
    pieces = np.split(xy, np.flatnonzero(np.isnan(xy[:, 0])))
    return sorted(tuple(map(tuple, p[~np.isnan(p[:, 0])].round(9))) for p in pieces if len(p) > 1)


@pytest.mark.parametrize("seed", range(3))
def test_boxes_are_matplotlibs_boxplot(seed):
    """The same quartiles, whiskers, caps, medians and points beyond, at the same places,
    as `Axes.boxplot` draws with the figure's widths."""
    rng = np.random.default_rng(seed)
    data = [rng.gamma(2, 30, size=n) for n in (1, 2, 9, 40, 200)]
    data[3][:3] = [400.0, 399.0, 0.5]  # points beyond the whiskers
    pos, width = [0.2, 1.2, 2.2, 3.2, 4.2], 0.34
    fig = Figure()
    ours, theirs = fig.subplots(1, 2)
    figures._boxes(ours, data, pos, width, "#E69F00")
    ref = theirs.boxplot(data, positions=pos, widths=width, patch_artist=True)

    (boxes,) = [c for c in ours.collections if isinstance(c, PolyCollection)]
    for path, patch in zip(boxes.get_paths(), ref["boxes"], strict=True):
        np.testing.assert_allclose(path.vertices[:4], patch.get_path().vertices[:4])
    lines, fliers = ours.get_lines()
    want = [
        tuple(map(tuple, line.get_xydata().round(9)))
        for kind in ("whiskers", "caps", "medians")
        for line in ref[kind]
    ]
    assert _segments(lines.get_xydata()) == sorted(want)
    np.testing.assert_allclose(
        fliers.get_xydata(), np.concatenate([f.get_xydata() for f in ref["fliers"]])
    )


@pytest.mark.parametrize("exp", ["sphere", "size", "random_pose"])
def test_every_text_lies_within_its_figure(exp):
    """Fixed margins leave room for every title, label and tick label: none is cut off
    at the figure's edge, for one panel and for a grid of them (size: two objects)."""
    df = synthetic_trials(n=3)
    g = df[df["experiment"] == exp]
    g = g.assign(body=body_labels(g))
    makers = [figures.success_figure, figures.time_figure]
    if g["orientation_deg"].notna().any():
        makers.append(figures.success_map_figure)
    for make in makers:
        fig = make(g, exp)
        FigureCanvasAgg(fig).draw()
        drawn = fig.get_tightbbox(fig.canvas.get_renderer())  # inches, what was drawn
        width, height = fig.get_size_inches()
        tol = 0.01
        assert drawn.x0 >= -tol and drawn.y0 >= -tol, (make.__name__, drawn)
        assert drawn.x1 <= width + tol and drawn.y1 <= height + tol, (make.__name__, drawn)
