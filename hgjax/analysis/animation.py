"""One trial's grasp search as an animated GIF: both fingertips' views and the residuals,
probe after probe, drawn with `show`'s artists and written by Pillow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hgjax.analysis.replay import Replay
from hgjax.analysis.show import (
    FINAL,
    STATES,
    THRESHOLD,
    FingerPath,
    Residuals,
    canvas,
    describe,
    draw_mesh,
    hex_rgb,
    posed,
    style_view,
    view_extent,
    view_window,
)
from hgjax.files import atomic_write

GIF_SIZE, GIF_DPI, GIF_FRAMES, GIF_FPS, GIF_HOLD_S, GIF_COLOURS = (8.4, 3.4), 75, 48, 8, 2.5, 64
"""The animation: inches, DPI (630 x 255 pixels), most frames, frames a second, how
long the last frame stays, palette size."""


def write_animation(r: Replay, mesh, path: Path, frames: int = GIF_FRAMES) -> Path:
    """The search as a GIF: both views and the residuals, probe after probe (at most
    `frames` frames, evenly spaced; the last held for `GIF_HOLD_S`)."""
    from PIL import Image

    fig = canvas(GIF_SIZE, GIF_DPI)
    grid = fig.add_gridspec(
        2,
        4,
        width_ratios=[1, 1, 0.1, 1.3],
        left=0.055,
        right=0.985,
        top=0.8,
        bottom=0.15,
        wspace=0.2,
        hspace=0.12,
    )
    world = posed(mesh, r.row)
    extent = view_extent(world, r)
    paths = []
    for i, side in enumerate((1, -1)):
        ax = fig.add_subplot(grid[:, i])
        ax.imshow(_mesh_image(world, side, extent), extent=view_window(side, extent), zorder=1)
        style_view(ax, side, extent)
        paths.append(FingerPath(ax, r, i, side))
    axes = [fig.add_subplot(grid[j, 3]) for j in range(2)]
    residuals = Residuals(*axes, r)
    axes[1].tick_params(labelbottom=True)
    axes[1].set_xlabel("probe", fontsize=9)
    title = fig.suptitle("", fontsize=8, x=0.015, ha="left")
    steps = np.unique(np.linspace(0, len(r.x) - 1, min(frames, len(r.x))).round().astype(int))

    def draw(p):
        for path_ in paths:
            path_.update(p)
        residuals.update(p)
        title.set_text(f"{describe(r)}\nprobe {p} of {len(r.x) - 1}, {r.t[p]:.0f} s")
        fig.canvas.draw()
        return Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3])

    # One palette for every frame, no dithering: what did not change between frames stays
    # the same bytes, and the GIF stores only what did. It is the last frame's (it holds
    # every colour), beside swatches of the key colours, which small marks would lose.
    last = np.asarray(draw(steps[-1]))
    keys = np.array([hex_rgb(c) for c in (*STATES.values(), FINAL, THRESHOLD)])
    band = keys[np.arange(last.shape[1]) * len(keys) // last.shape[1]]
    sample = np.concatenate([last, np.broadcast_to(band, (40, *band.shape))])
    palette = Image.fromarray(sample).quantize(GIF_COLOURS, method=Image.Quantize.MEDIANCUT)
    images = [draw(p).quantize(palette=palette, dither=Image.Dither.NONE) for p in steps]
    durations = [round(1000 / GIF_FPS)] * (len(images) - 1) + [round(1000 * GIF_HOLD_S)]

    def write(tmp):
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=durations,
            loop=0,
            optimize=True,
        )

    return atomic_write(Path(path), write)


def _mesh_image(world, side: int, extent, pixels: int = 240) -> np.ndarray:
    """`draw_mesh` as an RGBA image of the view's window, drawn once for every frame."""
    fig = canvas((pixels / 100, pixels / 100), 100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    draw_mesh(ax, world, side)
    x0, x1, y0, y1 = view_window(side, extent)
    ax.set(xlim=(x0, x1), ylim=(y0, y1))
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()
