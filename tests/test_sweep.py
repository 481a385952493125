"""Sweep files: loading, validation messages, expansion to trials, and fuzzing."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hgjax.errors import UserError
from hgjax.host.sweep import (
    COLUMNS,
    expand,
    load_sweep,
    object_label,
    parse_sweep,
    plan,
)
from hgjax.trial.params import ControllerParams
from scenes.decompose import Coacd

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"
QUICK = SWEEPS / "quick.toml"
PAPER = SWEEPS / "paper.toml"
MINIMAL = '[[experiment]]\nid = "a"\nobjects = ["sphere"]\n'
IDENTITY = ["experiment", "object", "scale", "step_size_mm", "orientation_deg", "trial"]
POSE = ["perturb_deg", "pos_x", "pos_y", "pos_z", "quat_w", "quat_x", "quat_y", "quat_z"]


def _parse(text: str, base_dir: Path = SWEEPS):
    return parse_sweep(text, source="x.toml", base_dir=base_dir)


def _by_identity(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows keyed by what a trial is, not where it sits: for order-independence checks."""
    keyed = frame.drop(columns="trial_id").fillna({"orientation_deg": -999.0})
    return keyed.set_index([*IDENTITY, "controller"]).sort_index()


# --------------------------------------------------------------------------- shipped files


def test_quick_loads_and_counts():
    sweep = load_sweep(QUICK)
    assert sweep.name == "quick"
    assert sweep.path == QUICK
    assert sweep.text == QUICK.read_text()
    assert sweep.noise_rad == 0.0
    counts = {e["experiment"]: e["trials"] for e in plan(sweep)["experiments"]}
    assert counts == {"sphere": 48, "concave_cube": 96}
    assert plan(sweep)["trials"] == 144 == len(expand(sweep))


def test_paper_plan_counts():
    result = plan(load_sweep(PAPER))
    counts = {e["experiment"]: e["trials"] for e in result["experiments"]}
    assert counts == {
        "sphere": 400, "cube": 2800, "cylinder": 2800, "concave_cube": 2800,
        "size": 5600, "random_pose": 400,
    }  # fmt: skip
    assert result["trials"] == sum(counts.values())
    objects = {e["experiment"]: e["objects"] for e in result["experiments"]}
    assert objects["cylinder"] == ["capped_cylinder"]
    assert objects["random_pose"] == ["capped_cylinder", "concave_cube"]


def test_paper_factors():
    exps = {e.id: e for e in load_sweep(PAPER).experiments}
    assert exps["sphere"].orientations_deg == ()
    assert exps["cube"].orientations_deg == (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
    assert exps["cube"].step_sizes_mm == tuple(float(s) for s in range(1, 11))
    assert exps["size"].scales == (1.5, 0.5)
    assert exps["random_pose"].pose == "random"
    assert exps["random_pose"].orientations_deg == ()


# --------------------------------------------------------------------------- expansion


@pytest.fixture(scope="module")
def quick_frame() -> pd.DataFrame:
    return expand(load_sweep(QUICK))


def test_expand_columns_and_ids(quick_frame):
    assert tuple(quick_frame.columns) == COLUMNS
    assert quick_frame["trial_id"].tolist() == list(range(len(quick_frame)))
    assert quick_frame["seed"].dtype == np.int64
    assert (quick_frame["seed"] >= 0).all()
    assert quick_frame["seed"].is_unique
    assert set(quick_frame["controller"]) == {"convex", "switching"}


def test_expand_quaternions_are_unit(quick_frame):
    quats = quick_frame[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    assert (quats[:, 0] >= 0).all()


def test_orientation_pose_is_about_y(quick_frame):
    cube = quick_frame[quick_frame["experiment"] == "concave_cube"]
    assert set(cube["orientation_deg"]) == {0.0, 45.0}
    assert (cube["perturb_deg"].abs() <= 5.0).all()
    assert cube["perturb_deg"].std() > 0.5
    angles = cube["orientation_deg"] + cube["perturb_deg"]
    xyzw = Rotation.from_euler("y", angles.to_numpy()[:, None], degrees=True).as_quat()
    wxyz = cube[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy()
    np.testing.assert_allclose(wxyz, xyzw[:, [3, 0, 1, 2]], atol=1e-12)
    assert (cube[["pos_x", "pos_y", "pos_z"]] == 0).all().all()


def test_sphere_without_orientation_is_perturbed(quick_frame):
    sphere = quick_frame[quick_frame["experiment"] == "sphere"]
    assert sphere["orientation_deg"].isna().all()
    assert (sphere["perturb_deg"].abs() > 0).any()
    assert (sphere["perturb_deg"].abs() <= 5.0).all()


def test_controllers_share_poses_but_not_seeds(quick_frame):
    pairs = quick_frame.fillna({"orientation_deg": -999.0}).groupby(IDENTITY)
    assert pairs.ngroups == len(quick_frame) // 2
    for _, cell in pairs:
        assert sorted(cell["controller"]) == ["convex", "switching"]
        assert (cell[POSE].nunique(dropna=False) == 1).all()
        assert cell["seed"].nunique() == 2


def test_seeds_and_perturbations_are_the_identities_digests():
    """Each trial's seed and pose perturbation as the module docstring defines them, from
    the trial's identity by `json.dumps`, SHA-256 and NumPy's `default_rng` (the
    expansion builds the JSON once per cell and draws without a Generator)."""
    import hashlib
    import itertools

    sweep = load_sweep(QUICK)
    key = ["experiment", "object_spec", "scale", "controller", "step_size_mm"]
    frame = expand(sweep).fillna({"orientation_deg": -1.0})
    frame = frame.set_index([*key, "orientation_deg", "trial"])

    def digest(parts):
        return hashlib.sha256(json.dumps(parts, separators=(",", ":")).encode()).digest()

    checked = 0
    for exp in sweep.experiments:
        for spec, scale, controller, step, orientation, trial in itertools.product(
            exp.objects, exp.scales, exp.controllers, exp.step_sizes_mm,
            exp.orientations_deg or (None,), range(exp.trials),
        ):  # fmt: skip
            identity = [sweep.seed, exp.id, object_label(spec), scale, step, orientation, trial]
            seed = int.from_bytes(digest(["trial", *identity, controller])[:8], "little") >> 1
            pose = int.from_bytes(digest(["pose", *identity])[:16], "little")
            angle = -1.0 if orientation is None else orientation
            row = frame.loc[(exp.id, spec, scale, controller, step, angle, trial)]
            assert row["seed"] == seed
            if exp.pose == "orientation":
                rng = np.random.default_rng(pose)
                assert row["perturb_deg"] == rng.uniform(-exp.perturb_deg, exp.perturb_deg)
            checked += 1
    assert checked == len(frame)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**128 - 1),
    low=st.floats(-1e3, 1e3),
    width=st.floats(0.0, 1e3),
)
def test_uniform_is_default_rngs(seed, low, width):
    from hgjax.host.sweep import _uniform

    want = np.random.default_rng(seed).uniform(low, low + width)
    assert _uniform(seed, low, low + width) == want


def test_trials_in_a_cell_differ(quick_frame):
    cell = quick_frame[(quick_frame["experiment"] == "sphere") & (quick_frame["step_size_mm"] == 2)]
    cell = cell[cell["controller"] == "convex"]
    assert cell["trial"].tolist() == list(range(8))
    assert cell["perturb_deg"].is_unique


def test_random_pose():
    text = (
        '[[experiment]]\nid = "r"\nobjects = ["cube"]\npose = "random"\n'
        "position_sd_mm = 4.0\ntrials = 400\nstep_sizes_mm = [2]\n"
    )
    frame = expand(_parse(text))
    assert frame["orientation_deg"].isna().all() and frame["perturb_deg"].isna().all()
    positions = frame[frame["controller"] == "convex"][["pos_x", "pos_y", "pos_z"]].to_numpy()
    assert 0.0034 < positions.std() < 0.0046  # metres
    quats = frame[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    assert abs(quats[:, 1:].mean()) < 0.05  # spread over SO(3), not about one axis


def test_expand_ignores_order_and_other_experiments():
    a = '[[experiment]]\nid = "a"\nobjects = ["sphere", "cube"]\norientations_deg = [0, 30]\n'
    b = '[[experiment]]\nid = "b"\nobjects = ["cube"]\npose = "random"\ntrials = 3\n'
    c = '[[experiment]]\nid = "c"\nobjects = ["concave_cube"]\nscales = [0.5, 2]\n'
    base = _by_identity(expand(_parse("[defaults]\ntrials = 2\n" + a + b)))
    other = _by_identity(expand(_parse("[defaults]\ntrials = 2\n" + c + b + a)))
    pd.testing.assert_frame_equal(base, other.loc[base.index])


def test_expand_depends_on_sweep_seed():
    one = expand(_parse("seed = 1\n" + MINIMAL))
    two = expand(_parse("seed = 2\n" + MINIMAL))
    assert not np.allclose(one["perturb_deg"], two["perturb_deg"])
    assert not (one["seed"] == two["seed"]).any()
    pd.testing.assert_frame_equal(one, expand(_parse("seed = 1\n" + MINIMAL)))


def test_orientation_range_includes_stop():
    text = "[defaults]\norientations_deg = {start = -30, stop = 30, step = 15}\n" + MINIMAL
    assert _parse(text).experiments[0].orientations_deg == (-30.0, -15.0, 0.0, 15.0, 30.0)
    text = "[defaults]\norientations_deg = {start = 0, stop = 100, step = 45}\n" + MINIMAL
    assert _parse(text).experiments[0].orientations_deg == (0.0, 45.0, 90.0)


def test_defaults_and_overrides():
    sweep = _parse(
        '[defaults]\ntrials = 3\nscales = [2]\n[[experiment]]\nid = "a"\nobjects = ["cube"]\n'
        'trials = 5\ncontrollers = ["switching"]\n'
    )
    exp = sweep.experiments[0]
    assert (exp.trials, exp.scales, exp.controllers) == (5, (2.0,), ("switching",))
    assert exp.step_sizes_mm == (1.0, 2.0, 4.0) and exp.perturb_deg == 5.0
    assert (sweep.name, sweep.seed, sweep.chunk_size, sweep.record) == ("x", 0, None, 0)
    assert sweep.path is None


def test_controller_and_sensing_reach_params():
    sweep = _parse("[controller]\ntau_f = 0.2\ndwell = 0\n[sensing]\nnoise_deg = 2\n" + MINIMAL)
    params = sweep.experiments[0].params()
    assert params.tau_f == 0.2 and params.dwell == 0.0
    assert params.noise_rad == pytest.approx(math.radians(2))
    assert params.a1 == ControllerParams().a1


def test_an_experiment_overrides_controller_and_sensing():
    sweep = _parse(
        "[controller]\ntau_f = 0.2\ndwell = 0\n[sensing]\nnoise_deg = 2\n"
        '[[experiment]]\nid = "a"\nobjects = ["cube"]\n'
        '[[experiment]]\nid = "b"\nobjects = ["cube"]\n'
        "controller = {tau_f = 0.05, recovery_attempts = 0}\nsensing = {noise_deg = 0}\n"
    )
    a, b = (e.params() for e in sweep.experiments)
    assert (a.tau_f, a.dwell, a.recovery_attempts) == (0.2, 0.0, 3.0)
    assert a.noise_rad == pytest.approx(math.radians(2))
    assert (b.tau_f, b.dwell, b.recovery_attempts, b.noise_rad) == (0.05, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "table, message",
    [
        (
            "controller = {recovery_attempts = 4}",
            "recovery_attempts must be an integer from 0 to 3",
        ),
        ("controller = {recovery_attempts = 1.5}", "recovery_attempts must be an integer >= 0"),
        ("controller = {tau = 1}", "unknown key 'tau'"),
        ("controller = {step_size = 1}", "step_size cannot be set here"),
        ("sensing = {noise = 1}", "unknown key 'noise'"),
        ("sensing = {noise_deg = -1}", "noise_deg must be a non-negative number"),
    ],
)
def test_experiment_overrides_are_checked(table, message):
    with pytest.raises(UserError, match=message):
        _parse(f'[[experiment]]\nid = "a"\nobjects = ["cube"]\n{table}\n')


def test_sensing_mode_is_geometric_by_default_and_set_per_sweep_or_experiment():
    geometric = _parse(MINIMAL).experiments[0]
    assert (geometric.sensing, geometric.coacd_threshold, geometric.coacd()) == (
        "geometric", None, None)  # fmt: skip
    sweep = _parse(
        'sensing = "physics"\n'
        '[[experiment]]\nid = "a"\nobjects = ["cube"]\n'
        '[[experiment]]\nid = "b"\nobjects = ["cube"]\nsensing = "geometric"\n'
        '[[experiment]]\nid = "c"\nobjects = ["cube"]\n'
        "sensing = {force_noise_n = 0.02, torque_noise_nmm = 0.1, coacd_threshold = 0.1}\n"
    )
    a, b, c = sweep.experiments
    assert sweep.sensing == "physics"
    assert (a.sensing, a.coacd_threshold, a.noise_rad) == ("physics", Coacd().threshold, 0.0)
    assert (a.params().force_noise, a.params().torque_noise) == (0.0, 0.0)
    assert (b.sensing, b.coacd_threshold) == ("geometric", None)
    assert (c.sensing, c.coacd()) == ("physics", Coacd(threshold=0.1))
    assert c.params().force_noise == 0.02
    assert c.params().torque_noise == pytest.approx(1e-4)  # N m
    assert (a.params().hold_squeeze, b.params().hold_squeeze) == (1.0, 1.0)
    squeeze = _parse('sensing = {mode = "physics", hold_squeeze_n = 3}\n' + MINIMAL)
    assert squeeze.experiments[0].params().hold_squeeze == 3.0


def test_a_sensing_table_inherits_and_a_switch_of_mode_drops_the_other_modes_keys():
    sweep = _parse(
        '[sensing]\nmode = "physics"\nforce_noise_n = 0.01\ncoacd_threshold = 0.2\n'
        '[[experiment]]\nid = "a"\nobjects = ["cube"]\nsensing = {torque_noise_nmm = 0.2}\n'
        '[[experiment]]\nid = "b"\nobjects = ["cube"]\n'
        'sensing = {mode = "geometric", noise_deg = 1}\n'
    )
    a, b = sweep.experiments
    assert (a.sensing, a.coacd_threshold, a.noise_rad) == ("physics", 0.2, 0.0)
    assert (a.force_noise, a.torque_noise) == (0.01, pytest.approx(2e-4))
    assert (b.sensing, b.coacd_threshold, b.force_noise, b.torque_noise) == (
        "geometric", None, 0.0, 0.0)  # fmt: skip
    assert b.params().noise_rad == pytest.approx(math.radians(1))
    back = _parse(
        "[sensing]\nnoise_deg = 2\n"
        '[[experiment]]\nid = "a"\nobjects = ["cube"]\nsensing = "physics"\n'
    ).experiments[0]
    assert (back.sensing, back.noise_rad) == ("physics", 0.0)


def test_geometric_sweeps_expand_as_before():
    """Sensing is no part of a trial's identity: the quick sweep's rows are unchanged by
    a sensing table that names the default."""
    text = QUICK.read_text().replace("[sensing]\n", '[sensing]\nmode = "geometric"\n')
    pd.testing.assert_frame_equal(expand(load_sweep(QUICK)), expand(_parse(text)))


@pytest.mark.parametrize(
    "sensing, message",
    [
        ('sensing = "phisics"', "mode must be one of 'geometric', 'physics' (did you mean"),
        ("sensing = 3", "sensing must be a mode ('geometric' or 'physics') or a table, got 3"),
        ("sensing = {mode = 1}", "mode must be one of 'geometric', 'physics', got 1"),
        ("sensing = {coacd_threshold = 0.1}", "coacd_threshold applies only to mode = 'physics'"),
        ('sensing = {mode = "physics", coacd_threshold = 0}', "coacd_threshold must be a number"),
        ('sensing = {mode = "physics", coacd_threshold = true}', "coacd_threshold must be a num"),
        ('sensing = {mode = "physics", pieces = 8}', "unknown key 'pieces'"),
        ('sensing = {mode = "physics", noise_deg = 2}', "noise_deg applies only to mode = 'geo"),
        ("sensing = {force_noise_n = 0.1}", "force_noise_n applies only to mode = 'physics'"),
        ("sensing = {torque_noise_nmm = 0.1}", "torque_noise_nmm applies only to mode = 'ph"),
        ('sensing = {mode = "physics", force_noise_n = -1}', "force_noise_n must be a non-neg"),
        ('sensing = {mode = "physics", torque_noise_nmm = inf}', "torque_noise_nmm must be"),
        ("sensing = {hold_squeeze_n = 2}", "hold_squeeze_n applies only to mode = 'physics'"),
        ('sensing = {mode = "physics", hold_squeeze_n = 0}', "hold_squeeze_n must be a positive"),
    ],
)  # fmt: skip
def test_bad_sensing_is_one_line(sensing, message):
    for text in (f'[[experiment]]\nid = "a"\nobjects = ["cube"]\n{sensing}\n',
                 sensing.replace("sensing = {", "[sensing]\n").replace(", ", "\n").rstrip("}")
                 + "\n" + MINIMAL if "{" in sensing else f"{sensing}\n{MINIMAL}"):  # fmt: skip
        with pytest.raises(UserError) as info:
            _parse(text)
        assert message in str(info.value) and "\n" not in str(info.value)


def test_object_variants_are_built_in_objects():
    sweep = _parse(
        '[[experiment]]\nid = "a"\nobjects = ["concave_cube(depth_mm=10, rim_mm=25)", "cube"]\n'
    )
    assert sweep.experiments[0].objects == ("concave_cube(rim_mm=25,depth_mm=10)", "cube")
    assert set(expand(sweep)["object"]) == {"concave_cube(rim_mm=25,depth_mm=10)", "cube"}
    with pytest.raises(UserError, match="unknown dimension 'rim'.*did you mean 'rim_mm'"):
        _parse('[[experiment]]\nid = "a"\nobjects = ["concave_cube(rim=25)"]\n')


def test_mesh_path_resolves_relative_to_sweep(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "mug.stl").write_text("solid mug\nendsolid mug\n")
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[[experiment]]\nid = "m"\nobjects = ["meshes/mug.stl", "cube"]\n')
    sweep = load_sweep(sweep_file)
    spec = sweep.experiments[0].objects[0]
    assert Path(spec).is_absolute() and object_label(spec) == "mug"
    frame = expand(sweep)
    assert set(frame["object"]) == {"mug", "cube"}
    assert set(frame["object_spec"]) == {spec, "cube"}
    assert sweep.name == "s"


# --------------------------------------------------------------------------- refusals

EXP = '[[experiment]]\nid = "a"\nobjects = ["sphere"]\n'
RANDOM = '[[experiment]]\nid = "r"\nobjects = ["cube"]\npose = "random"\n'


def _d(body: str) -> str:
    """A sweep whose [defaults] table holds `body`."""
    return f"[defaults]\n{body}\n{EXP}"


BAD = [
    # (sweep text, words the one-line message must contain)
    ("seeed = 1\n" + EXP, ["seeed", "did you mean 'seed'"]),
    (_d("step_size_mm = [1]"), ["step_size_mm", "did you mean 'step_sizes_mm'"]),
    ("[sensor]\nnoise_deg = 1\n" + EXP, ["[sensor]", "did you mean 'sensing'"]),
    ("[experiments]\nid = 'a'\n", ["[experiments]", "did you mean 'experiment'"]),
    ("seed = true\n" + EXP, ["seed", "integer"]),
    ("seed = -1\n" + EXP, ["seed", "-1"]),
    ("seed = 1.0\n" + EXP, ["seed", "integer"]),
    ("name = ''\n" + EXP, ["name"]),
    ("name = 3\n" + EXP, ["name"]),
    ("defaults = 3\n" + EXP, ["defaults", "table"]),
    (_d("trials = true"), ["[defaults]", "trials", "true"]),
    (_d("trials = 0"), ["trials", ">= 1"]),
    (_d("trials = 2.0"), ["trials", "integer"]),
    (_d("step_sizes_mm = []"), ["step_sizes_mm", "non-empty", "[]"]),
    (_d("step_sizes_mm = [0]"), ["step_sizes_mm", "positive"]),
    (_d("step_sizes_mm = [-1]"), ["step_sizes_mm", "positive"]),
    (_d("step_sizes_mm = [1, 'a']"), ["step_sizes_mm"]),
    (_d("step_sizes_mm = [1, true]"), ["step_sizes_mm"]),
    (_d("step_sizes_mm = [nan]"), ["step_sizes_mm"]),
    (_d("step_sizes_mm = [inf]"), ["step_sizes_mm"]),
    (_d("step_sizes_mm = 2"), ["step_sizes_mm", "list"]),
    (_d("step_sizes_mm = [2, 2.0]"), ["step_sizes_mm", "twice"]),
    (_d("scales = [0]"), ["scales", "positive"]),
    (_d("scales = []"), ["scales", "non-empty"]),
    (_d("perturb_deg = -1"), ["perturb_deg"]),
    (_d("controllers = ['convx']"), ["controllers", "did you mean 'convex'"]),
    (_d("controllers = []"), ["controllers", "non-empty"]),
    (_d("controllers = ['convex', 'convex']"), ["controllers", "twice"]),
    (_d("pose = 'randum'"), ["pose", "did you mean 'random'"]),
    (_d("orientations_deg = {start=0, stop=90, step=0}"), ["orientations_deg.step"]),
    (_d("orientations_deg = {start=0, stop=90, step=-5}"), ["orientations_deg.step"]),
    (_d("orientations_deg = {start=90, stop=0, step=15}"), ["orientations_deg.stop"]),
    (_d("orientations_deg = {start=0, stop=400, step=15}"), ["orientations_deg.stop"]),
    (_d("orientations_deg = {start=0, stop=90}"), ["orientations_deg.step"]),
    (_d("orientations_deg = {start=0, stop=90, step=1e-300}"), ["orientations_deg"]),
    (_d("orientations_deg = {stop=9, step=1, strat=1}"), ["'strat'", "did you mean 'start'"]),
    (_d("orientations_deg = [0, 400]"), ["orientations_deg", "[-360, 360]"]),
    (_d("orientations_deg = [-361]"), ["orientations_deg", "[-360, 360]"]),
    (_d("orientations_deg = '0:90'"), ["orientations_deg"]),
    (_d("orientations_deg = [0, 0]"), ["orientations_deg", "twice"]),
    (_d("objects = ['sphere']"), ["[defaults]", "'objects'"]),
    ("[run]\nchunk_size = 0\n" + EXP, ["[run]", "chunk_size"]),
    ("[run]\nchunk_size = 1.5\n" + EXP, ["chunk_size", "integer"]),
    ("[run]\nrecord = -1\n" + EXP, ["record"]),
    ("[run]\nchunksize = 8\n" + EXP, ["chunksize", "did you mean 'chunk_size'"]),
    ("[sensing]\nnoise_deg = -1\n" + EXP, ["[sensing]", "noise_deg"]),
    ("[sensing]\nnoise_deg = 'x'\n" + EXP, ["noise_deg"]),
    ("[controller]\nstep_size = 0.004\n" + EXP, ["[controller]", "step_size", "step_sizes_mm"]),
    ("[controller]\nnoise_rad = 0.1\n" + EXP, ["noise_rad", "noise_deg"]),
    ("[controller]\nforce_noise = 0.1\n" + EXP, ["force_noise", "force_noise_n"]),
    ("[controller]\nhold_squeeze = 2\n" + EXP, ["hold_squeeze", "hold_squeeze_n"]),
    ("[controller]\ntaux_f = 0.1\n" + EXP, ["taux_f", "did you mean 'tau_f'"]),
    ("[controller]\ntau_f = 0\n" + EXP, ["tau_f", "positive"]),
    ("[controller]\nbeta = true\n" + EXP, ["beta"]),
    ("[controller]\nswitching = true\n" + EXP, ["switching"]),
    ("", ["experiment", "no experiments"]),
    ("experiment = []\n", ["experiment", "no experiments"]),
    ("[experiment]\nid = 'a'\nobjects = ['sphere']\n", ["experiment", "[[experiment]]"]),
    ("experiment = [1]\n", ["experiment", "[[experiment]]"]),
    (EXP + EXP, ["id 'a'", "twice"]),
    ("[[experiment]]\nobjects = ['sphere']\n", ["experiment #1", "id", "required"]),
    ("[[experiment]]\nid = 'Cube'\nobjects = ['cube']\n", ["experiment #1", "id must", "'Cube'"]),
    ("[[experiment]]\nid = 'a'\n", ["experiment 'a'", "objects", "required"]),
    ("[[experiment]]\nid = 'a'\nobjects = []\n", ["experiment 'a'", "objects", "non-empty"]),
    ("[[experiment]]\nid = 'a'\nobjects = 'cube'\n", ["objects", "list"]),
    ("[[experiment]]\nid = 'a'\nobjects = ['cube', 'cube']\n", ["objects", "'cube'"]),
    ("[[experiment]]\nid = 'a'\nobjects = ['no_such.stl']\n", ["objects", "no_such.stl"]),
    ("[[experiment]]\nid = 'a'\nobjects = ['concave_cub']\n", ["did you mean 'concave_cube'"]),
    ("[[experiment]]\nid = 'a'\nobjects = ['cube']\nscale = [2]\n", ["did you mean 'scales'"]),
    (EXP + "position_sd_mm = 2\n", ["experiment 'a'", "position_sd_mm", "random"]),
    (RANDOM + "orientations_deg = [0, 45]\n", ["experiment 'r'", "orientations_deg", "random"]),
    (RANDOM + "perturb_deg = 3\n", ["perturb_deg", "random"]),
    (RANDOM + "position_sd_mm = -3\n", ["position_sd_mm"]),
    ("seed = \n" + EXP, ["invalid TOML", "line 1"]),
    (EXP + "trials = [1,\n", ["invalid TOML", "end of document"]),
    ('[[experiment]]\nid = "a"\n"id" = "b"\n', ["invalid TOML", "line 3"]),
]  # fmt: skip


@pytest.mark.parametrize(("text", "words"), BAD, ids=[str(i) for i in range(len(BAD))])
def test_refusals_are_one_line_naming_the_field(text, words):
    with pytest.raises(UserError) as info:
        _parse(text)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("x.toml: ")
    for word in words:
        assert word in message, f"{word!r} not in {message!r}"


def test_random_pose_ignores_inherited_orientations():
    exp = _parse("[defaults]\norientations_deg = [0, 45]\n" + RANDOM).experiments[0]
    assert exp.orientations_deg == () and exp.perturb_deg == 0.0


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"nope\.toml: cannot read") as info:
        load_sweep(tmp_path / "nope.toml")
    assert "\n" not in str(info.value)


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(UserError, match="cannot read"):
        load_sweep(tmp_path)


def test_not_utf8(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"name = '\xff'\n")
    with pytest.raises(UserError, match="UTF-8"):
        load_sweep(path)


def test_mesh_path_relative_to_the_sweep_not_the_cwd(tmp_path):
    (tmp_path / "mug.stl").write_text("solid\n")
    text = '[[experiment]]\nid = "m"\nobjects = ["mug.stl"]\n'
    assert _parse(text, base_dir=tmp_path).experiments[0].objects == (str(tmp_path / "mug.stl"),)
    with pytest.raises(UserError, match="mug.stl"):
        _parse(text, base_dir=tmp_path / "elsewhere")


# --------------------------------------------------------------------------- fuzzing


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)  # repr gives inf, -inf, 1e+300
    if isinstance(value, int | str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{" + ", ".join(_toml_pairs(value)) + "}"
    return "[" + ", ".join(map(_toml_value, value)) + "]"


def _toml_pairs(table: dict) -> list[str]:
    return [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]


def _toml(doc: dict) -> str:
    """A small TOML writer: scalars first, then [tables], then [[arrays of tables]]."""
    simple = {k: v for k, v in doc.items() if not isinstance(v, dict) and not _is_table_array(v)}
    lines = _toml_pairs(simple)
    for key, value in doc.items():
        if isinstance(value, dict):
            lines += [f"[{json.dumps(key)}]", *_toml_pairs(value)]
        elif _is_table_array(value):
            for table in value:
                lines += [f"[[{json.dumps(key)}]]", *_toml_pairs(table)]
    return "\n".join(lines) + "\n"


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


KEYS = ["name", "seed", "trials", "controllers", "step_sizes_mm", "step_size_mm", "scales",
        "orientations_deg", "perturb_deg", "pose", "position_sd_mm", "id", "objects",
        "chunk_size", "record", "noise_deg", "tau_f", "start", "stop", "step", "bogus"]  # fmt: skip
SCALARS = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.sampled_from([0, 1, 2, 15, 90, -1, 361]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["convex", "switching", "sphere", "cube", "random", "orientation", ""]),
    st.text(max_size=8),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.sampled_from(KEYS), inner, max_size=3),
    ),
    max_leaves=8,
)
QUICK_DOC = tomllib.loads(QUICK.read_text())


def _tables(doc: dict) -> list[dict]:
    tables = [doc]
    for value in doc.values():
        tables += [value] if isinstance(value, dict) else value if _is_table_array(value) else []
    return tables


@st.composite
def mutated_quick(draw) -> dict:
    doc = json.loads(json.dumps(QUICK_DOC))  # a deep copy
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(_tables(doc)))
        action = draw(st.sampled_from(["drop", "change", "insert"]))
        if action == "drop" and table:
            del table[draw(st.sampled_from(sorted(table)))]
        elif action == "change" and table:
            table[draw(st.sampled_from(sorted(table)))] = draw(VALUES)
        else:
            table[draw(st.sampled_from(KEYS))] = draw(VALUES)
    return doc


def _parse_or_refuse(text: str) -> None:
    try:
        sweep = _parse(text)
    except UserError as err:
        assert "\n" not in str(err)
        return
    if plan(sweep)["trials"] <= 2000:
        frame = expand(sweep)
        assert len(frame) == plan(sweep)["trials"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_quick())
def test_fuzz_mutated_quick(doc):
    _parse_or_refuse(_toml(doc))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_fuzz_text_edits(data):
    text = QUICK.read_text()
    start = data.draw(st.integers(0, len(text)))
    stop = data.draw(st.integers(start, min(len(text), start + 40)))
    inserts = ["", "=", "[", "]", "\n", '"', "x = 1\n", "[[experiment]]\n"]
    insert = data.draw(st.sampled_from(inserts))
    _parse_or_refuse(text[:start] + insert + text[stop:])
