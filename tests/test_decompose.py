"""Convex pieces of an object: the hull of a convex mesh, CoACD's otherwise, through the
disk cache and the shipped files."""

import numpy as np
import pytest
import trimesh

from scenes import decompose
from scenes.objects import load_object


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """A fresh cache directory per test, so no test reads another's (or the user's)."""
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def coacd_calls(monkeypatch):
    """Every CoACD run, counted (the real one runs)."""
    calls = []
    real = decompose._coacd

    def counted(mesh, params):
        calls.append(params)
        return real(mesh, params)

    monkeypatch.setattr(decompose, "_coacd", counted)
    return calls


def _ell() -> trimesh.Trimesh:
    """An L of two 20 mm boxes: concave, and quick to cut."""
    a = trimesh.creation.box([0.04, 0.02, 0.02])
    b = trimesh.creation.box([0.02, 0.02, 0.02])
    b.apply_translation([-0.01, 0.02, 0.0])
    return trimesh.boolean.union([a, b], engine="manifold")


FAST = decompose.Coacd(threshold=0.05, preprocess_mode="off")
"""The L is a clean manifold: without the remeshing, CoACD cuts it in about a second."""


def _volume(parts) -> float:
    return sum(trimesh.convex.convex_hull(p).volume for p in parts)


@pytest.mark.parametrize("name", ["sphere", "cube"])
def test_a_convex_mesh_is_one_piece_its_hull(name, coacd_calls):
    mesh = load_object(name)
    (piece,) = decompose.pieces(mesh)
    assert _volume([piece]) == pytest.approx(mesh.volume, rel=1e-9)
    assert coacd_calls == []


def test_a_concave_mesh_is_cut_once_then_read_from_the_cache(coacd_calls, cache_dir):
    mesh = _ell()
    first = decompose.pieces(mesh, FAST)
    assert len(first) >= 2 and len(coacd_calls) == 1
    # The union of the pieces is the L: each box's volume, not the hull's.
    assert _volume(first) == pytest.approx(mesh.volume, rel=0.01)
    assert mesh.convex_hull.volume > 1.15 * mesh.volume
    again = decompose.pieces(mesh, FAST)
    assert len(coacd_calls) == 1 and len(list(cache_dir.glob("pieces-*.npz"))) == 1
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_changed_parameter_or_mesh_misses_the_cache(coacd_calls):
    mesh = _ell()
    decompose.pieces(mesh, FAST)
    decompose.pieces(mesh, FAST._replace(seed=1))
    moved = mesh.copy()
    moved.apply_translation([0.001, 0.0, 0.0])
    decompose.pieces(moved, FAST)
    assert [p.seed for p in coacd_calls] == [0, 1, 0]


def test_a_shipped_file_is_read_when_its_key_matches(tmp_path, monkeypatch, coacd_calls):
    monkeypatch.setattr(decompose, "SHIPPED", tmp_path / "shipped")
    mesh = _ell()
    params = FAST
    decompose.ship(mesh, "ell", params)
    assert len(coacd_calls) == 1
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path / "empty"))
    decompose.pieces(mesh, params)
    assert len(coacd_calls) == 1  # the shipped file, not CoACD nor the cache
    decompose.pieces(mesh, params._replace(seed=2))
    assert len(coacd_calls) == 2  # another key: not the shipped file


def test_the_shipped_sweeps_objects_never_run_coacd(monkeypatch):
    """CI's guarantee: the concave cube's and the capped cylinder's shipped files match
    the meshes built here and `Coacd`'s defaults."""

    def refuse(mesh, params):
        raise AssertionError("CoACD ran: the shipped decomposition's key did not match")

    monkeypatch.setattr(decompose, "_coacd", refuse)
    for name in ("concave_cube", "capped_cylinder"):
        mesh = load_object(name)
        parts = decompose.pieces(mesh)
        # The pieces fill the object, their hulls bridging its cavities only a little
        # (the concave cube's by 18%, where its own hull adds 105%).
        assert len(parts) > 1
        assert 0.99 * mesh.volume < _volume(parts) < 1.25 * mesh.volume
