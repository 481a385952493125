"""Object meshes: geometry against independent formulas, the cache, and every refusal."""

import json
import math

import numpy as np
import pytest
import trimesh

import scenes.objects as objects
from hgjax.errors import UserError
from hgjax.trial import geometry
from scenes.triangles import triangles_from_mesh


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    """A fresh cache directory per test, so no test reads another's (or the user's) cache."""
    path = tmp_path / "cache"
    monkeypatch.setenv("HGJAX_CACHE", str(path))
    return path


def _refusal(spec, scale=1.0) -> str:
    """The message `load_object` refuses with; it must be one line."""
    with pytest.raises(UserError) as info:
        objects.load_object(spec, scale)
    message = str(info.value)
    assert "\n" not in message and message.strip() == message
    return message


def _write(mesh: trimesh.Trimesh, path) -> str:
    """Export `mesh` (format from the suffix) and return the path as a string."""
    mesh.export(str(path))
    return str(path)


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("name", objects.OBJECT_NAMES)
def test_named_objects_are_single_outward_solids(name):
    mesh = objects.load_object(name)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.volume > 0
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)
    assert objects.object_label(name) == name


def test_sphere_volume():
    volume = objects.load_object("sphere").volume
    assert volume == pytest.approx(4 / 3 * math.pi * 0.030**3, rel=0.02)


def test_cube_volume_is_exact():
    assert objects.load_object("cube").volume == pytest.approx(0.050**3, rel=1e-12)


def test_concave_cube_volume():
    mesh = objects.load_object("concave_cube")
    info = objects.summary(mesh)
    assert info["volume"] / info["hull_volume"] < 0.8
    half, rim, depth = 0.028, 0.0274, 0.012
    big_r = (rim**2 + depth**2) / (2 * depth)
    cap = math.pi * depth**2 * (3 * big_r - depth) / 3
    assert mesh.volume == pytest.approx((2 * half) ** 3 - 6 * cap, rel=0.01)
    assert 4000 <= info["triangles"] <= 8000


def _flat_seen_head_on(mesh, points):
    """Whether the +x face is flat (normal within 0.5° of +x) at each (y, z) of `points`,
    cast head-on along -x."""
    points = np.asarray(points, float)
    origins = np.column_stack([np.full(len(points), 0.1), points])
    directions = np.tile([-1.0, 0.0, 0.0], (len(points), 1))
    hit = geometry.cast(
        triangles_from_mesh(mesh.vertices, mesh.faces, dtype=np.float64),
        origins,
        directions,
        np.full(len(points), 0.2),
    )
    assert np.all(np.asarray(hit.hit))
    return np.asarray(hit.normal)[:, 0] > math.cos(math.radians(0.5))


def test_concave_cube_is_flat_only_near_its_corners():
    """SPEC §4: each cavity's rim comes within about a millimetre of the face's edge
    midpoints: the flat part of a face is its four corner patches, no band along an edge."""
    mesh = objects.load_object("concave_cube")
    normal, area = mesh.face_normals, mesh.area_faces
    flat = normal[:, 0] > math.cos(math.radians(0.5))
    # A square of side 56 mm less a disc of radius 27.4 mm: 1 - pi 27.4^2 / 56^2 = 0.248.
    share = area[flat].sum() / 0.056**2
    assert share == pytest.approx(1 - math.pi * 0.0274**2 / 0.056**2, abs=0.01)
    # From 1 mm inside each edge's midpoint to the centre, the face is cavity all the way.
    inward = np.linspace(0.001, 0.027, 27)
    for sy, sz in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        line = np.column_stack([sy * (0.028 - inward), sz * (0.028 - inward)])
        assert not _flat_seen_head_on(mesh, line).any()
    # Near a corner it is flat.
    assert _flat_seen_head_on(mesh, [[0.026, 0.026], [-0.026, 0.024]]).all()
    # The dimpled variant keeps bands along the edges: flat 3 mm inside each midpoint.
    banded = objects.load_object("concave_cube(rim_mm=19,depth_mm=19)")
    assert _flat_seen_head_on(banded, [[0.025, 0], [0, -0.025]]).all()


def test_capped_cylinder_volume_and_shape():
    mesh = objects.load_object("capped_cylinder")
    r, length, h, rim = 0.022, 0.060, 0.006, 0.0225
    big_r = (rim**2 + h**2) / (2 * h)
    # The dish's cap is cut from the end plane; where it overhangs the side, the part
    # outside the cylinder (a thin ring) was never material.
    expected = math.pi * r**2 * length - math.pi * h**2 * (3 * big_r - h) / 3
    assert mesh.volume == pytest.approx(expected, rel=0.01)
    drop = (length / 2 + big_r - h - math.sqrt(big_r**2 - r**2)) - length / 2  # < 0
    # The facets of the cutter lie just inside its sphere: 0.05 mm of slack.
    np.testing.assert_allclose(mesh.extents, (length + drop, 2 * r, 2 * r), atol=5e-5)
    # The dish bottom lies on the axis, `h` inside the +x end.
    on_axis = mesh.vertices[np.hypot(mesh.vertices[:, 1], mesh.vertices[:, 2]) < 1e-9]
    assert on_axis[:, 0].max() - mesh.bounds[0, 0] == pytest.approx(length - h, abs=1e-6)


def test_capped_cylinder_dish_spans_the_whole_end():
    """SPEC §4: no flat annulus between the dish and the side; the -x end is flat."""
    mesh = objects.load_object("capped_cylinder")
    normal, area = mesh.face_normals, mesh.area_faces
    axial = np.abs(normal[:, 0]) > math.cos(math.radians(0.5))
    plus = axial & (normal[:, 0] > 0)
    minus = axial & (normal[:, 0] < 0)
    assert area[plus].sum() == 0.0  # nothing flat faces +x
    assert area[minus].sum() == pytest.approx(math.pi * 0.022**2, rel=0.01)
    annulus = objects.load_object("capped_cylinder(rim_mm=17)")
    flat = annulus.face_normals[:, 0] > math.cos(math.radians(0.5))
    ring = math.pi * (0.022**2 - 0.017**2)
    assert annulus.area_faces[flat].sum() == pytest.approx(ring, rel=0.02)


def test_variants_parse_label_and_refuse():
    assert objects.object_label("concave_cube(rim_mm=25, depth_mm=12)") == "concave_cube(rim_mm=25)"
    assert objects.object_label("concave_cube()") == "concave_cube"
    assert objects.parse_builtin("capped_cylinder(rim_mm=17)") == (
        "capped_cylinder",
        {"rim_mm": 17.0},
    )
    with pytest.raises(UserError, match="unknown dimension 'rim'.*did you mean 'rim_mm'"):
        objects.load_object("concave_cube(rim=25)")
    with pytest.raises(UserError, match="rim_mm must be a positive number"):
        objects.load_object("concave_cube(rim_mm=-1)")
    with pytest.raises(UserError, match="rim_mm must be between 0 and half of side_mm"):
        objects.load_object("concave_cube(rim_mm=40)")


def test_scale_multiplies_volume():
    base = objects.load_object("concave_cube").volume
    assert objects.load_object("concave_cube", 1.5).volume == pytest.approx(3.375 * base)
    assert objects.load_object("concave_cube", 0.5).volume == pytest.approx(0.125 * base)


# --------------------------------------------------------------------------- cache


def test_cache_hit_returns_identical_mesh(cache_dir, monkeypatch):
    first = objects.load_object("concave_cube", 1.5)
    assert len(list(cache_dir.glob("*.npz"))) == 1

    def fail():
        raise AssertionError("rebuilt despite a cache entry")

    monkeypatch.setitem(objects._BUILDERS, "concave_cube", fail)
    second = objects.load_object("concave_cube", 1.5)
    np.testing.assert_array_equal(first.vertices, second.vertices)
    np.testing.assert_array_equal(first.faces, second.faces)
    assert first.vertices.dtype == second.vertices.dtype == np.float64


def test_one_build_serves_every_scale_to_the_bit(cache_dir):
    """A built-in is built once a process (`objects._built`) and each scale scales a
    copy: the mesh at 1.5 after the one at 1.0 is the mesh built for 1.5 alone, and
    scaling it changed nothing of the other."""
    objects._built.cache_clear()
    alone = objects.load_object("concave_cube", 1.5)
    for entry in cache_dir.glob("*.npz"):
        entry.unlink()
    objects._built.cache_clear()
    unit = objects.load_object("concave_cube", 1.0)
    shared = objects.load_object("concave_cube", 1.5)
    assert objects._built.cache_info().hits == 1
    np.testing.assert_array_equal(alone.vertices, shared.vertices)
    np.testing.assert_array_equal(alone.faces, shared.faces)
    kept = objects._built("concave_cube")  # never scaled: as the builder made it
    np.testing.assert_array_equal(kept.vertices, objects._BUILDERS["concave_cube"]().vertices)
    assert np.ptp(unit.vertices, axis=0) == pytest.approx(np.ptp(alone.vertices, axis=0) / 1.5)


def test_corrupt_cache_entry_is_rebuilt(cache_dir):
    first = objects.load_object("cube")
    (entry,) = cache_dir.glob("*.npz")
    entry.write_bytes(b"not a zip")
    np.testing.assert_array_equal(objects.load_object("cube").vertices, first.vertices)


def test_edited_file_is_rebuilt(tmp_path):
    path = tmp_path / "part.stl"
    _write(trimesh.creation.box(extents=(0.02, 0.02, 0.02)), path)
    assert objects.load_object(path).volume == pytest.approx(0.02**3)
    _write(trimesh.creation.box(extents=(0.03, 0.02, 0.02)), path)
    assert objects.load_object(path).volume == pytest.approx(0.03 * 0.02**2)


# --------------------------------------------------------------------------- user files


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply"])
def test_user_mesh_loads_centred(tmp_path, suffix):
    box = trimesh.creation.box(extents=(0.04, 0.02, 0.03))
    box.apply_translation((0.5, -0.2, 0.1))
    path = _write(box, tmp_path / f"my_part{suffix}")
    mesh = objects.load_object(path, 0.5)
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(mesh.extents, (0.02, 0.01, 0.015), rtol=1e-6)
    assert mesh.volume == pytest.approx(0.04 * 0.02 * 0.03 * 0.125, rel=1e-6)
    assert objects.object_label(path) == "my_part"


def test_inward_wound_file_is_fixed(tmp_path):
    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    box.invert()
    assert box.volume < 0
    assert objects.load_object(_write(box, tmp_path / "inside_out.stl")).volume > 0


# --------------------------------------------------------------------------- refusals


def test_refuses_open_mesh(tmp_path):
    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    box.update_faces(np.arange(1, len(box.faces)))
    path = _write(box, tmp_path / "open.stl")
    message = _refusal(path)
    assert path in message and "watertight" in message


def test_refuses_two_bodies(tmp_path):
    a = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    b = a.copy().apply_translation((0.04, 0.0, 0.0))
    path = _write(trimesh.util.concatenate([a, b]), tmp_path / "two.stl")
    message = _refusal(path)
    assert path in message and "2 separate bodies" in message


def test_refuses_missing_file(tmp_path):
    path = str(tmp_path / "nowhere.stl")
    message = _refusal(path)
    assert path in message and "not found" in message


def test_refuses_garbage_stl(tmp_path):
    path = tmp_path / "garbage.stl"
    path.write_bytes(np.random.default_rng(0).bytes(500))
    assert str(path) in _refusal(str(path))


def test_refuses_unsupported_extension(tmp_path):
    path = tmp_path / "part.step"
    path.write_text("ISO-10303-21;")
    message = _refusal(str(path))
    assert str(path) in message and ".step" in message


def test_refuses_flat_mesh(tmp_path):
    # Two triangles back to back: watertight, one body, zero volume.
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0]], faces=[[0, 1, 2], [0, 2, 1]]
    )
    assert "degenerate" in _refusal(_write(flat, tmp_path / "flat.ply"))


def test_unknown_name_suggests_close_match():
    message = _refusal("concave_cub")
    assert "did you mean 'concave_cube'" in message
    assert all(name in message for name in objects.OBJECT_NAMES)
    with pytest.raises(UserError, match="did you mean 'concave_cube'"):
        objects.object_label("concave_cub")
    assert "did you mean" not in _refusal("zzzz")


@pytest.mark.parametrize("scale", [0, -1, float("nan"), float("inf"), "big"])
def test_refuses_bad_scale(scale):
    assert "scale" in _refusal("cube", scale)


def test_refuses_metre_sized_box(tmp_path):
    path = _write(trimesh.creation.box(extents=(1.0, 1.0, 1.0)), tmp_path / "huge.stl")
    message = _refusal(path)
    assert path in message and "too large" in message and "between the fingers" in message
    assert "millimetres" not in message


def test_millimetre_file_gets_units_hint(tmp_path):
    path = _write(trimesh.creation.box(extents=(40.0, 40.0, 40.0)), tmp_path / "mm.stl")
    assert "millimetres" in _refusal(path)
    assert objects.load_object(path, 0.001).volume == pytest.approx(0.04**3)


def test_refuses_scale_too_small():
    assert "too small" in _refusal("sphere", 0.05)


def test_refuses_directory(tmp_path):
    assert "directory" in _refusal(str(tmp_path))


# --------------------------------------------------------------------------- outputs


def test_summary_keys_and_types():
    info = objects.summary(objects.load_object("capped_cylinder"))
    assert set(info) == {
        "triangles",
        "watertight",
        "volume",
        "hull_volume",
        "bbox_min",
        "bbox_max",
        "bodies",
    }
    assert type(info["triangles"]) is int and type(info["bodies"]) is int
    assert type(info["watertight"]) is bool
    assert type(info["volume"]) is float and type(info["hull_volume"]) is float
    for key in ("bbox_min", "bbox_max"):
        assert len(info[key]) == 3 and all(type(x) is float for x in info[key])
    assert info["bodies"] == 1 and info["watertight"]
    json.dumps(info)


@pytest.mark.parametrize("name", objects.OBJECT_NAMES)
def test_ray_caster_triangles_are_unit_outward(name):
    mesh = objects.load_object(name)
    tri = triangles_from_mesh(mesh.vertices, mesh.faces, dtype=np.float64)._asdict()
    tri = {key: np.asarray(value) for key, value in tri.items()}
    # Booleans leave zero-area slivers (collinear corners) that keep the mesh closed; no
    # ray can hit them, so the caster leaves them out. Every other face is there once.
    real = np.flatnonzero(mesh.area_faces > 0)
    n = len(real)
    # Rows are stored cluster by cluster; put the real ones back in the mesh's face order.
    face = tri.pop("face")
    assert sorted(face[face >= 0]) == real.tolist()
    rows = np.flatnonzero(face >= 0)[np.argsort(face[face >= 0])]
    for key in ("v0", "e1", "e2", "normal"):
        assert np.all(tri[key][face < 0] == 0), f"{key}: padding rows are degenerate"
        tri[key] = tri[key][rows]
        assert tri[key].shape == (n, 3) and tri[key].dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(tri["normal"], axis=1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(
        tri["v0"] + tri["e1"], mesh.vertices[mesh.faces[real, 1]], rtol=0, atol=1e-15
    )
    # Outward: the normals agree with trimesh's, and the divergence theorem gives +volume.
    np.testing.assert_allclose(tri["normal"], mesh.face_normals[real], atol=1e-6)
    centroid = tri["v0"] + (tri["e1"] + tri["e2"]) / 3
    area = 0.5 * np.linalg.norm(np.cross(tri["e1"], tri["e2"]), axis=1)
    volume = np.sum(area * np.einsum("ij,ij->i", centroid, tri["normal"])) / 3
    assert volume == pytest.approx(mesh.volume, rel=1e-6)
    if name == "sphere":
        assert np.all(np.einsum("ij,ij->i", tri["normal"], centroid) > 0)


def test_the_run_vocabulary_names_the_builtin_objects():
    """`hgjax.names.OBJECTS`, which the command's help reads without importing trimesh,
    are the objects this module builds."""
    from hgjax.names import OBJECTS

    assert objects.OBJECT_NAMES == OBJECTS
