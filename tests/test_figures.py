"""The report's figures: the running-time boxes against matplotlib's own box plots, and
every text of every figure within the figure (its margins are fixed, not laid out)."""

import numpy as np
import pandas as pd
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


def _cells_figure(with_labels):
    """A heatmap whose cells are labelled by `with_labels(ax, xy, texts, colours)`."""
    fig = Figure(figsize=(4, 3), dpi=figures.DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.1, 0.1, 0.8, 0.8])
    rate = np.random.default_rng(0).uniform(0, 1, (4, 5))
    ax.imshow(rate, vmin=0, vmax=1, cmap="viridis", aspect="auto", origin="lower")
    xy = [(j, i) for i in range(4) for j in range(5)]
    texts = [f"{100 * rate[i, j]:.0f}" for j, i in xy]
    colours = ["black" if rate[i, j] > 0.6 else "white" for j, i in xy]
    with_labels(ax, xy, texts, colours)
    fig.canvas.draw()
    return fig, np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float), ax


def _centroid(m: np.ndarray) -> np.ndarray:
    """(row, column) of an image's weighted centre."""
    rows, cols = np.indices(m.shape)
    return np.array([(rows * m).sum(), (cols * m).sum()]) / m.sum()


def test_cell_labels_look_like_matplotlibs_texts():
    """`CellLabels` stamps each text where `Axes.text(ha="center", va="center")` draws
    it, to within a pixel, with the same ink: per cell, the centroid and the sum of
    the difference from the bare heatmap agree."""

    def texts(ax, xy, texts, colours):
        for (x, y), s, c in zip(xy, texts, colours, strict=True):
            ax.text(x, y, s, ha="center", va="center", fontsize=7, color=c)

    def stamps(ax, xy, texts, colours):
        ax.add_artist(figures.CellLabels(xy, texts, colours, fontsize=7))

    _, bare, ax = _cells_figure(lambda *a: None)
    _, want, _ = _cells_figure(texts)
    _, got, _ = _cells_figure(stamps)
    assert not np.array_equal(want, bare)
    height = bare.shape[0]
    for x, y in [(j, i) for i in range(4) for j in range(5)]:
        (x0, y0), (x1, y1) = ax.transData.transform([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)])
        rows = slice(int(height - y1) + 2, int(height - y0) - 2)  # the buffer's rows: top first
        cols = slice(int(x0) + 2, int(x1) - 2)
        ink = [np.abs(img[rows, cols] - bare[rows, cols]).sum(axis=2) for img in (want, got)]
        assert ink[0].sum() > 0
        assert ink[1].sum() == pytest.approx(ink[0].sum(), rel=0.1), (x, y)
        centres = [_centroid(m) for m in ink]
        assert np.abs(centres[1] - centres[0]).max() < 1.0, (x, y, centres)


def test_cell_labels_draw_as_texts_elsewhere_than_agg():
    """Saved as SVG (another renderer), the labels are the texts themselves: matplotlib
    writes each text drawn as a comment holding its string."""
    import io

    def svg(with_labels):
        out = io.StringIO()
        _cells_figure(with_labels)[0].savefig(out, format="svg")
        return out.getvalue().count("<!-- ")

    labelled = svg(lambda ax, xy, t, c: ax.add_artist(figures.CellLabels(xy, t, c, fontsize=7)))
    assert labelled - svg(lambda *a: None) == 20


def test_a_kept_figure_draws_as_a_fresh_one(tmp_path):
    """`draw` with `kept` (a figure of the same layout emptied and drawn again) writes
    the PNG that a new figure writes, pixel for pixel: for every figure of a sweep of
    several layouts, one experiment without a success (no boxes, no y ticks) in a
    layout drawn before and after it, running times a tenth of the figure's before,
    grids of panels (size)."""
    from PIL import Image

    df = synthetic_trials(n=2, controllers=("convex", "switching", "mine"))
    sphere, size = (df[df["experiment"] == e] for e in ("sphere", "size"))
    failed = sphere.assign(experiment="sphere_a", success=False, outcome="timeout_cycling")
    two = sphere[sphere["controller"] != "mine"]
    two = two.assign(experiment="sphere_b", time_s=two["time_s"] / 10)  # limits anew
    df = pd.concat([sphere, failed, two, size, size.assign(experiment="size_b")])
    fresh, kept = tmp_path / "fresh", tmp_path / "kept"
    fresh.mkdir()
    kept.mkdir()
    for job in figures.figure_jobs(df, fresh):
        figures.draw(*job)
    layouts = {}
    for job in figures.figure_jobs(df, kept):
        figures.draw(*job, layouts)
    names = sorted(p.name for p in fresh.iterdir())
    assert len(names) == 12 and len(layouts) < len(names)
    for name in names:
        want, got = (np.asarray(Image.open(d / name)) for d in (fresh, kept))
        np.testing.assert_array_equal(got, want, err_msg=name)
