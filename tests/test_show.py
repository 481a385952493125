"""Seeing a trial: a replay is the recorded trial, `hgjax show` draws it (with MuJoCo's
rendered view where a headless renderer is installed), `hgjax run` draws each
experiment's typical trials for the report, and bad input is one line."""

from __future__ import annotations

import ctypes.util
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from test_runner import _sphere_and_concave_cube

from hgjax import seeing
from hgjax.analysis import animation, pictures, replay, show
from hgjax.analysis.figures import DPI, save
from hgjax.cli import main
from hgjax.errors import UserError
from hgjax.host.runner import run_sweep
from hgjax.host.sweep import parse_sweep
from hgjax.render import default_gl
from scenes.scene import build_scene

pytestmark = pytest.mark.usefixtures("float32_and_cache")  # conftest.py

# One trial per controller on the sphere and on the concave cube at 45°: 4 trials, the
# first of each experiment recorded.
SWEEP = _sphere_and_concave_cube("seeing", seed=11, trials=1, steps="[4]", angles="[45]")
SWEEP = SWEEP.replace("[defaults]", "[run]\nrecord = 1\n[defaults]")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "seeing"
    return run_sweep(parse_sweep(SWEEP, "seeing.toml"), out, progress=False, report=False)


@pytest.fixture(scope="module")
def run(run_dir):
    return replay.load_run(run_dir)


def _pixels(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def _count(pixels: np.ndarray, colour: str, tol: int = 0) -> int:
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(pixels.astype(int) - rgb).max(axis=-1) <= tol).sum())


def test_a_replay_is_the_recorded_trial(run):
    """Every trial simulated again from its inputs ends as the run's row says: the same
    outcome and probe count, the final contacts to float32 rounding; and where the run
    kept a record, probe by probe the same record."""
    ids = list(run.trials.index)
    again = seeing.replay(dataclasses.replace(run, records=None), ids)
    for r in again:
        row = run.trials.loc[r.trial_id]
        assert not r.recorded
        assert r.outcome == row["outcome"], r.trial_id
        assert len(r.x) == row["n_probes"] + 1, r.trial_id
        np.testing.assert_allclose(r.x[-1], replay.final_contacts(row), rtol=0, atol=1e-6)
        np.testing.assert_allclose(r.n[-1], replay.final_contacts(row, "normal"), atol=1e-5)
        assert replay.mismatch(r) is None
    recorded = set(run.records["trial_id"])
    assert len(recorded) == 2  # the first trial of each experiment
    kept = {r.trial_id: r for r in seeing.replay(run, ids) if r.recorded}
    assert set(kept) == recorded
    for r in again:
        if r.trial_id in kept:
            k = kept[r.trial_id]
            np.testing.assert_allclose(r.x, k.x, rtol=0, atol=1e-6)
            np.testing.assert_array_equal(r.phase, k.phase)
            np.testing.assert_allclose(r.force, k.force, rtol=1e-5, atol=1e-6)


def test_a_different_replay_is_said(run):
    (r,) = seeing.replay(run, [int(run.trials.index[0])])
    moved = dataclasses.replace(r, x=r.x + 1e-4)
    assert "final contacts" in replay.mismatch(moved)
    other = dataclasses.replace(r, outcome="lost_contact", x=r.x[:1])
    assert "outcome lost_contact" in replay.mismatch(other)


def test_select_by_id_and_filter(run):
    trials = run.trials
    assert replay.select(trials, "2") == 2
    first_cube = int(trials.index[trials["experiment"] == "concave_cube"][0])
    assert replay.select(trials, "experiment=concave_cube") == first_cube
    assert replay.select(trials, " experiment = concave_cube , controller=switching ") == (
        int(trials.index[(trials["experiment"] == "concave_cube")][1])
    )
    assert replay.select(trials, "n_probes>=0,success=true") in set(trials.index[trials.success])
    for spec, words in [
        ("99", "no such trial"),
        ("experiment=cube", "no trial of the run meets it"),
        ("colour=red", "no column 'colour'"),
        ("expriment=cube", "did you mean 'experiment'"),
        ("n_probes>many", "is a number"),
        ("success=maybe", "true or false"),
        ("experiment>cube", "compare it with = or !="),
        ("first failure", "not a trial id nor a term"),
    ]:
        with pytest.raises(UserError, match=words):
            replay.select(trials, spec)


def test_typical_trials():
    trials = pd.DataFrame(
        {
            "success": [True, True, True, False, False, False, False],
            "outcome": ["done"] * 3 + ["timeout_cycling"] + ["timeout_equilibrium"] * 3,
            "n_probes": [10, 50, 30, 400, 300, 100, 200],
        },
        index=[10, 11, 12, 13, 14, 15, 16],
    )
    assert replay.typical(trials, True) == 12  # median 30 probes
    assert replay.typical(trials, False) == 16  # the commonest failure, median 200
    assert replay.typical(trials, False, "timeout_cycling") == 13
    assert replay.typical(trials, False, "lost_contact") is None
    assert replay.typical(trials[trials.success], False) is None


def test_state_colours_follow_the_record():
    # convex, concave, recover, then the end (DONE) keeps the state before it
    phase = np.array([[0, 0], [1, 0], [2, 1], [3, 3], [3, 3]])
    np.testing.assert_array_equal(show.state_index(phase), [[0, 0], [1, 0], [2, 1], [2, 1], [2, 1]])


def test_figure_has_its_size_and_draws_the_paths(run, tmp_path):
    (r,) = seeing.replay(run, [replay.select(run.trials, "experiment=concave_cube")])
    mesh = build_scene(r.row["object_spec"], r.row["scale"]).mesh
    path = save(show.trial_figure(r, mesh, (), "no renderer in this test"), tmp_path / "t.png")
    pixels = _pixels(path)
    assert pixels.shape == (round(show.FIGSIZE[1] * DPI), round(show.FIGSIZE[0] * DPI), 3)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200  # a shaded mesh, not blank
    assert _count(pixels, show.STATES["convex law"]) > 300  # the paths (and the legend)
    assert _count(pixels, show.FINAL) > 100  # the final contacts and their normals


def _renderer_missing() -> str | None:
    """Why MuJoCo's headless renderer cannot run here, or None when it can."""
    backend = os.environ.get("MUJOCO_GL") or default_gl()
    library = {"osmesa": "OSMesa", "egl": "EGL"}.get(backend)
    if library and ctypes.util.find_library(library) is None:
        return f"MUJOCO_GL={backend} needs lib{library}, not installed (.ci/run installs it)"
    return None


def test_show_draws_the_figure_with_the_hand_and_an_animation(run_dir, tmp_path):
    """The command as a user runs it, in a process of its own (MuJoCo picks its renderer
    when first imported): the figure, its rendered views and the GIF."""
    missing = _renderer_missing()
    if missing:
        pytest.skip(missing)
    png, gif = tmp_path / "trial.png", tmp_path / "trial.gif"
    args = ["show", str(run_dir), "--trial", "experiment=concave_cube,controller=convex"]
    r = subprocess.run(
        [sys.executable, "-c", "import sys; from hgjax.cli import main; sys.exit(main())", *args]
        + ["--out", str(png), "--animate", str(gif)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "no rendered view" not in r.stderr, r.stderr
    assert f"wrote {png}" in r.stdout and f"wrote {gif}" in r.stdout
    pixels = _pixels(png)
    assert pixels.shape == (round(show.FIGSIZE[1] * DPI), round(show.FIGSIZE[0] * DPI), 3)
    # The rendered views fill the left quarter: the object's blue and the hand's skin.
    left = pixels[:, : pixels.shape[1] // 4].astype(int)
    blue = (left[..., 2] > left[..., 0] + 60).sum()
    skin = ((left[..., 0] > left[..., 2] + 30) & (left[..., 0] > 120)).sum()
    assert blue > 5000 and skin > 5000, (blue, skin)
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames > 5
        assert image.size == tuple(round(v * animation.GIF_DPI) for v in animation.GIF_SIZE)
        image.seek(image.n_frames - 1)
        assert len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 20
    assert gif.stat().st_size < 500_000


RENDER_AGAINST_MUJOCO = r"""
import sys
import numpy as np
from hgjax import render
render.choose_gl()
import mujoco
from scenes.scene import build_scene, open_pose

scene = build_scene("concave_cube", 1.0)
q = open_pose()
x = np.array([[0.03, 0.0, 0.01], [-0.03, 0.0, 0.01]])
n = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
quat, pos = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
views, note = render.render_grasp(scene, quat, pos, q, x, n)
assert note is None, note
# The reference: MuJoCo's own Renderer, one colour render a view, the pixels left at the
# clear colour (black: the lit scene draws none) whitened. Its depth render is a
# segmentation render (unlit, flat colours), whose silhouettes a GL implementation may
# rasterise a pixel apart from the lit render's: it checks the background only loosely.
m = render._render_model(scene.model)
d = mujoco.MjData(m)
d.qpos[:], d.mocap_pos[0], d.mocap_quat[0] = q, pos, quat
mujoco.mj_kinematics(m, d)
m.vis.global_.offwidth, m.vis.global_.offheight = 640, 480
height, width = render.SIZE
far = m.vis.map.zfar * m.stat.extent
with mujoco.Renderer(m, height, width) as renderer:
    for view, image in zip(render.CAMERAS, views, strict=True):
        camera = mujoco.MjvCamera()
        camera.lookat[:] = view["lookat"]
        camera.distance, camera.azimuth = view["distance"], view["azimuth"]
        camera.elevation = view["elevation"]
        renderer.disable_depth_rendering()
        renderer.update_scene(d, camera)
        render._mark(renderer.scene, x, n)
        rgb = renderer.render().copy()
        background = np.all(rgb == 0, axis=-1)
        rgb[background] = render.BACKGROUND
        renderer.enable_depth_rendering()
        renderer.update_scene(d, camera)
        render._mark(renderer.scene, x, n)  # the marks in both: one may lie off the object
        unlit = renderer.render() >= 0.99 * far
        assert image.shape == rgb.shape and image.dtype == rgb.dtype
        differ = np.any(image != rgb, axis=-1)
        white = float(np.all(image == 255, axis=-1).mean())
        assert not differ.any() and 0.2 < white < 0.95, (
            int(differ.sum()),
            int((differ & background).sum()),
            int(np.abs(image.astype(int) - rgb).max()),
            white,
        )
        assert np.mean(background != unlit) < 1e-3, int((background != unlit).sum())
print("same")
"""


def test_the_rendered_views_are_mujocos_renders(tmp_path):
    """`render.render_grasp`'s one render a view gives, pixel for pixel, what MuJoCo's
    `Renderer` gives with its colour render (the background white)."""
    missing = _renderer_missing()
    if missing:
        pytest.skip(missing)
    r = subprocess.run(
        [sys.executable, "-c", RENDER_AGAINST_MUJOCO],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert r.returncode == 0 and r.stdout.strip() == "same", r.stderr[-2000:]


def test_prepared_replays_compile_once(run, monkeypatch):
    """`seeing.prepare`'s thread compiles the replays' program (one trace per record
    length), and the replays then run it (`rollout.traced`): no second trace."""
    from hgjax.host import checks
    from hgjax.trial import rollout

    monkeypatch.setattr(seeing, "_MODELS", {})
    rollout.traced.clear_cache()
    sweep = run.sweep
    lengths = {rollout.max_probes(e.params()) for e in sweep.experiments}
    assert len(lengths) == 1
    seeing.prepare(sweep, checks.trials_of(sweep)).join()
    assert rollout.traced._cache_size() == 1  # one program: one length, one model
    again = seeing.replay(dataclasses.replace(run, records=None), list(run.trials.index))
    assert [r.outcome for r in again] == list(run.trials["outcome"])
    assert rollout.traced._cache_size() == 1


@pytest.fixture(scope="module")
def pictured(tmp_path_factory):
    """A run by `hgjax run`, with its typical trials' pictures, and what it printed."""
    root = tmp_path_factory.mktemp("pictured")
    sweep = root / "seeing.toml"
    sweep.write_text(SWEEP.replace("record = 1", "record = 0"))
    said = subprocess.run(
        [sys.executable, "-c", "import sys; from hgjax.cli import main; sys.exit(main())"]
        + ["run", str(sweep), "--out", str(root / "run"), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert said.returncode == 0, said.stderr
    return root / "run", said


def test_run_draws_the_typical_trials(pictured):
    out, said = pictured
    assert "pictures" in said.stdout and f"wrote {out / 'trials.parquet'}" in said.stdout
    index = json.loads((out / "trials" / "pictures.json").read_text())
    trials = pd.read_parquet(out / "trials.parquet").set_index("trial_id")
    assert [{k: v for k, v in e.items() if k != "rendered"} for e in index] == pictures.picks(
        trials
    )
    for entry in index:
        assert entry["rendered"] == (_renderer_missing() is None)
        assert trials.loc[entry["trial_id"], "outcome"] == entry["outcome"]
        assert (entry["kind"] == "success") == (entry["outcome"] == "done")
        pixels = _pixels(out / entry["file"])
        assert pixels.shape == (round(show.FIGSIZE[1] * DPI), round(show.FIGSIZE[0] * DPI), 3)
    for exp, g in trials.groupby("experiment"):
        kinds = {e["kind"] for e in index if e["experiment"] == exp}
        assert ("success" in kinds) == bool(g["success"].any())
        assert ("failure" in kinds) == bool((~g["success"]).any())


def test_the_report_links_the_typical_trials(pictured):
    out, _ = pictured
    index = json.loads((out / "trials" / "pictures.json").read_text())
    report = (out / "report.md").read_text()
    for exp in ("sphere", "concave_cube"):
        section = report.split(f"## Experiment `{exp}`")[1].split("## Experiment")[0]
        entries = [e for e in index if e["experiment"] == exp]
        assert "### Typical trials" in section
        for e in entries:
            assert f"]({e['file']})" in section and f"trial {e['trial_id']}, " in section
        assert pictures.typical_pictures(out, exp) == entries
    (out / index[0]["file"]).unlink()  # a picture gone: the rebuilt report leaves it out
    assert main(["report", str(out)]) == 0
    assert f"]({index[0]['file']})" not in (out / "report.md").read_text()


def test_run_without_pictures(tmp_path):
    out = tmp_path / "run"
    sweep = tmp_path / "seeing.toml"
    sweep.write_text(SWEEP.replace("record = 1", "record = 0"))
    assert main(["run", str(sweep), "--out", str(out), "--no-progress", "--no-pictures"]) == 0
    assert not (out / "trials").exists()
    assert "### Typical trials" not in (out / "report.md").read_text()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--trial", "0", "--out", "{tmp}/t.jpg"], "must end in .png"),
        (["--trial", "0", "--out", "{tmp}/no/t.png"], "does not exist"),
        (["--trial", "0", "--out", "{tmp}/t.png", "--animate", "{tmp}/t.mp4"], "end in .gif"),
        (["--trial", "99", "--out", "{tmp}/t.png"], "no such trial"),
        (["--trial", "experiment=cube", "--out", "{tmp}/t.png"], "meets it"),
        (["--out", "{tmp}/t.png"], "--trial"),
    ],
)
def test_show_refuses_bad_input_in_one_line(run_dir, tmp_path, capsys, args, words):
    args = [a.format(tmp=tmp_path) for a in args]
    assert main(["show", str(run_dir), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hgjax: ") and err.count("\n") == 1 and words in err, err


def test_show_refuses_a_missing_run(tmp_path, capsys):
    assert main(["show", str(tmp_path / "none"), "--trial", "0", "--out", "t.png"]) == 2
    assert "no such run directory" in capsys.readouterr().err
