"""`hgjax scene OBJECT --section FILE.png`: the PNG, the outline's surface types, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from hgjax.analysis.figures import DPI
from hgjax.analysis.section import FIGSIZE, FILL, KINDS, section, surface_kinds, write_section
from hgjax.cli import main
from scenes.objects import load_object

CONCAVE, FLAT, CONVEX = -1, 0, 1


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """A fresh mesh cache per test, so no test reads or writes the user's."""
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path / "cache"))


def _pixels(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def _count(pixels: np.ndarray, colour: str) -> int:
    """Pixels of exactly this colour ("#RRGGBB")."""
    rgb = [int(colour[i : i + 2], 16) for i in (1, 3, 5)]
    return int(np.all(pixels == rgb, axis=-1).sum())


def _cut(spec: str, axis: int = 2):
    mesh = load_object(spec)
    _, segments, kinds = section(mesh, axis, surface_kinds(mesh))
    return segments, kinds, np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)


@pytest.mark.parametrize(("spec", "outline"), [("cube", "flat"), ("concave_cube", "concave")])
def test_png_has_its_size_fill_and_outline(tmp_path, spec, outline):
    path = write_section(spec, tmp_path / f"{spec}.png")
    pixels = _pixels(path)
    assert pixels.shape == (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI), 3)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # not blank
    assert _count(pixels, FILL) > 0.03 * pixels.shape[0] * pixels.shape[1]
    # The legend's swatch alone is a few hundred pixels; the outline is thousands.
    assert _count(pixels, KINDS[outline]) > 2000
    if spec == "cube":
        assert _count(pixels, KINDS["concave"]) < 500


def test_concave_cube_outline_is_mostly_concave():
    for axis in (2, 1):
        _, kinds, length = _cut("concave_cube", axis)
        assert (kinds == CONCAVE).any()
        assert not (kinds == CONVEX).any()
        assert length[kinds == CONCAVE].sum() > 0.9 * length.sum()


def test_cube_outline_is_flat():
    for axis in (2, 1):
        _, kinds, _ = _cut("cube", axis)
        assert (kinds == FLAT).all()


def test_capped_cylinder_is_concave_only_at_its_dish():
    for axis in (2, 1):
        segments, kinds, _ = _cut("capped_cylinder", axis)
        middle_x = segments[:, :, 0].mean(axis=1)
        assert (kinds == CONCAVE).any()
        assert (middle_x[kinds == CONCAVE] > 0).all()  # the dish is at the +x end
        end = np.all(segments[:, :, 0] < segments[:, :, 0].min() + 0.5, axis=1)
        assert end.any() and (kinds[end] == FLAT).all()  # the flat -x end
        assert (kinds == CONVEX).any()  # the round side


def test_cli_writes_the_png_after_the_summary(tmp_path, capsys):
    path = tmp_path / "cube.png"
    assert main(["scene", "cube", "--section", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("object") and out[-1] == f"wrote {path}"
    assert path.stat().st_size > 0
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed away


@pytest.mark.parametrize(
    ("name", "message"),
    [("cube.jpg", "must end in .png"), ("missing/cube.png", "does not exist")],
)
def test_cli_refuses_a_bad_section_path(tmp_path, capsys, name, message):
    assert main(["scene", "cube", "--section", str(tmp_path / name)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before the scene is built
    assert len(captured.err.splitlines()) == 1
    assert captured.err.startswith("hgjax: ") and message in captured.err
