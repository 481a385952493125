"""Every bad input is refused before a run writes anything: one line, exit code 2, and
`--out` left as it was. A run directory in which no trial finished is not protected."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh

from hgjax.cli import main
from hgjax.errors import UserError
from hgjax.host import checks, rundir
from hgjax.host.sweep import expand, parse_sweep

ONE_OBJECT = """
[defaults]
trials = {trials}
controllers = ["convex"]
step_sizes_mm = [2]
scales = [{scale}]
[[experiment]]
id = "e"
objects = ["{object}"]
orientations_deg = {orientations}
"""


def _sweep(tmp_path, object="sphere", trials=1, scale=1, orientations="[0]"):
    path = tmp_path / "sweep.toml"
    path.write_text(
        ONE_OBJECT.format(object=object, trials=trials, scale=scale, orientations=orientations)
    )
    return path


def _refused(capsys, sweep, out, needle):
    """`hgjax run SWEEP --out OUT` refused with one line naming `needle`."""
    assert main(["run", str(sweep), "--out", str(out), "--no-report", "--no-progress"]) == 2
    lines = [
        line
        for line in capsys.readouterr().err.splitlines()
        if not line.startswith("Failed to import")  # MJX's note on an optional backend
    ]
    assert len(lines) == 1 and lines[0].startswith("hgjax: "), lines
    assert needle in lines[0], lines[0]
    return lines[0]


def _mesh_file(tmp_path, name, mesh=None, data=None):
    path = tmp_path / name
    if mesh is not None:
        mesh.export(path)
    else:
        path.write_bytes(data)
    return path.name


def test_a_sweep_too_large_to_hold_is_refused(tmp_path, capsys):
    sweep = _sweep(tmp_path, trials=1_000_000_000_000)
    line = _refused(capsys, sweep, tmp_path / "run", "1,000,000,000,000 trials")
    assert "memory" in line
    assert not (tmp_path / "run").exists()


def _open_box():
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    return trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)


@pytest.mark.parametrize(
    "name, make, needle",
    [
        ("open.stl", lambda: dict(mesh=_open_box()), "not watertight"),
        ("garbage.stl", lambda: dict(data=b"\x00\x17 not a mesh" * 7), "garbage.stl"),
        ("empty.stl", lambda: dict(data=b""), "empty.stl"),
        ("mm.stl", lambda: dict(mesh=trimesh.creation.box(extents=(50, 50, 50))), "millimetres"),
    ],
    ids=["open", "garbage", "empty", "millimetres"],
)
def test_a_bad_mesh_is_refused_before_the_run_directory_is_made(
    tmp_path, capsys, name, make, needle
):
    sweep = _sweep(tmp_path, object=_mesh_file(tmp_path, name, **make()))
    line = _refused(capsys, sweep, tmp_path / "run", needle)
    assert "experiment 'e'" in line
    assert not (tmp_path / "run").exists()


def test_the_millimetre_hint_when_followed_gives_a_sweep_that_passes(tmp_path):
    """`scales = [0.001]`, as the refusal suggests: every check passes."""
    name = _mesh_file(tmp_path, "mm.stl", mesh=trimesh.creation.box(extents=(50, 50, 50)))
    sweep = parse_sweep(_sweep(tmp_path, object=name, scale=0.001).read_text(), "x.toml", tmp_path)
    scenes = checks.scenes_of(sweep, checks.trials_of(sweep))
    (scene,) = scenes.values()
    np.testing.assert_allclose(scene.mesh.extents, 0.05)


def test_an_object_wider_than_the_open_hand_is_refused(tmp_path, capsys):
    name = _mesh_file(tmp_path, "box.stl", mesh=trimesh.creation.box(extents=(0.15,) * 3))
    sweep = _sweep(tmp_path, object=name, orientations="[0, 45, 90]")
    out = tmp_path / "run"
    out.mkdir()
    line = _refused(capsys, sweep, out, "does not fit in the open hand")
    spans = float(re.search(r"spans at least ([\d.]+) mm", line)[1])
    assert 150 <= spans <= 150 * np.sqrt(2) and "open fingertips are 140 mm apart" in line
    assert list(out.iterdir()) == []  # left as it was


def test_an_object_that_fits_in_some_poses_passes(tmp_path):
    """A bar too long across the fingers at 0° fits at 90°: its trials at 0° end
    unreachable, a result, not a bad input."""
    name = _mesh_file(tmp_path, "bar.stl", mesh=trimesh.creation.box(extents=(0.15, 0.05, 0.05)))
    text = _sweep(tmp_path, object=name, orientations="[0, 90]").read_text()
    sweep = parse_sweep(text, "x.toml", tmp_path)
    trials = expand(sweep)
    (scene,) = checks.scenes_of(sweep, trials).values()
    reach = checks.reach(scene.mesh.convex_hull.vertices, trials)
    at = trials["orientation_deg"].to_numpy()
    assert np.all(reach[at == 0] > 0.07) and np.all(reach[at == 90] < 0.07)


def test_a_directory_where_no_trial_finished_is_taken_over(tmp_path):
    """A run refused or killed before its first chunk leaves nothing to protect: a
    different sweep may claim it. Once a chunk is in, it may not."""
    one = parse_sweep(_sweep(tmp_path).read_text(), "one.toml")
    other = parse_sweep(_sweep(tmp_path, trials=2).read_text(), "other.toml")
    out = tmp_path / "run"
    rundir.claim(out, one)
    rundir.claim(out, other)
    assert (out / "sweep.toml").read_text() == other.text
    table = expand(other).head(1)
    rundir.write_chunk(out, table)
    with pytest.raises(UserError, match="different sweep"):
        rundir.claim(out, one)
    rundir.claim(out, other)  # its own sweep: a rerun continues it
