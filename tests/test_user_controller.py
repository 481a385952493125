"""A controller of one's own, written here as a user would write it, runs through
`hgjax run`, through the Python API, and matches its NumPy twin trial by trial; a bad
import path and an object that is no controller are refused with one line."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation
from test_runner import _run_cli

import hgjax
from hgjax.reference import law as plain
from hgjax.reference import serial
from hgjax.trial import controller as law
from hgjax.trial.machine import Phase
from hgjax.trial.params import ControllerParams
from scenes.scene import FINGERS, build_scene

# --------------------------------------------------------------------------------------
# The user's law: the switching law with hysteresis on the curvature signal. A finger's
# belief flips only after `needed` touches in a row whose σ says the other curvature.


class Hysteresis(NamedTuple):
    needed: int = 2  # touches in a row beyond a threshold that flip the belief


def _init(params):
    return jnp.bool_(False), jnp.int32(0)  # belief (True: concave), touches against it


def _update(sensed: hgjax.Sensed, state, params: Hysteresis):
    concave, streak = state
    s = sensed.settings
    sigma = law.curvature_signal(sensed.x_prev, sensed.n_prev, sensed.x, sensed.n)
    against = jnp.where(concave, sigma < -s.a1, sigma > s.a2)
    streak = jnp.where(sensed.touched, jnp.where(against, streak + 1, 0), streak)
    flip = streak >= params.needed
    concave, streak = jnp.where(flip, ~concave, concave), jnp.where(flip, 0, streak)
    dx = law.displacements(sensed.x, sensed.n, concave, sensed.step_size, s)
    return dx, (concave, streak)


hysteresis = hgjax.Controller(_init, _update, Hysteresis(), concave=lambda state: state[0])

# Its plain NumPy twin, for `hgjax.reference.serial.simulate`.


def _update_twin(sensed, state, params: Hysteresis):
    concave, streak = (np.array(a) for a in state)
    s = sensed.settings
    for i in np.flatnonzero(sensed.touched):
        sigma = plain.curvature_signal(sensed.x_prev[i], sensed.n_prev[i], sensed.x[i], sensed.n[i])
        against = sigma < -s.a1 if concave[i] else sigma > s.a2
        streak[i] = streak[i] + 1 if against else 0
        if streak[i] >= params.needed:
            concave[i], streak[i] = not concave[i], 0
    dx = plain.displacements(sensed.x, sensed.n, concave, sensed.step_size, s)
    return dx, (concave, streak)


hysteresis_twin = hgjax.Controller(
    lambda params: (np.bool_(False), np.int32(0)), _update_twin, Hysteresis()
)

not_a_controller = (_init, _update)

# --------------------------------------------------------------------------------------

HERE = Path(__file__).resolve().parent
NAME = "test_user_controller:hysteresis"
SWEEP = f"""
name = "mine"
seed = 11
[defaults]
trials = 2
controllers = ["convex", "switching", "{NAME}"]
step_sizes_mm = [3, 6]
[[experiment]]
id = "concave_cube"
objects = ["concave_cube"]
orientations_deg = [15]
"""


def _cli(args):
    """`hgjax` in a process of its own, this module on its import path."""
    path = os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])
    return _run_cli(args, env={"PYTHONPATH": path})


def _one_line(r) -> str:
    lines = [line for line in r.stderr.splitlines() if not line.startswith("Failed to import")]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("hgjax: "), r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """The sweep through `hgjax run`, report included, in a process of its own."""
    root = tmp_path_factory.mktemp("mine")
    (root / "mine.toml").write_text(SWEEP)
    r = _cli(["run", str(root / "mine.toml"), "--out", str(root / "run"), "--no-progress"])
    assert r.returncode == 0, r.stderr
    return root


def test_hgjax_run_runs_a_users_controller_beside_the_builtins(cli_run):
    """Its trials are a third level of the controller factor everywhere in the report."""
    table = pd.read_parquet(cli_run / "run" / "trials.parquet")
    assert list(pd.unique(table["controller"])) == ["convex", "switching", NAME]
    assert (table.groupby("controller").size() == 4).all()
    stats = json.loads((cli_run / "run" / "stats.json").read_text())["concave_cube"]
    assert set(stats["success"]) == {"convex", "switching", NAME}
    pairs = [(r["controller"], r["against"]) for r in stats["fisher_pairwise"]]
    assert pairs == [(NAME, "convex"), (NAME, "switching")]
    assert "controller" in stats["anova"]["terms"]
    report = (cli_run / "run" / "report.md").read_text()
    assert "hysteresis success" in report and "| hysteresis | convex-only |" in report


def test_the_python_api_gives_the_table_hgjax_run_wrote(cli_run):
    with jax.enable_x64(False):  # the runner's float32 program, as in the CLI
        frame = hgjax.run_sweep(cli_run / "mine.toml", progress=False)
    expected = pd.read_parquet(cli_run / "run" / "trials.parquet")
    pd.testing.assert_frame_equal(frame, expected)


def _poses(n):
    """Orientations about y, tilted slightly off the symmetry plane (as `test_rollout`:
    exactly in it rays graze mesh edges, where MuJoCo C and the JAX caster may pick
    different, equally right faces)."""
    rng = np.random.default_rng(5)
    about_y = Rotation.from_rotvec(
        np.c_[np.zeros(n), np.deg2rad(rng.uniform(0, 90, n)), np.zeros(n)]
    )
    tilt = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.03)
    return (about_y * tilt).as_quat()[:, [3, 0, 1, 2]]


def test_the_users_controller_matches_its_numpy_twin_trial_by_trial():
    """float64 on both sides: the same contact after every probe, the same outcome, the
    same probe count and time, and the record shows the law's own CONCAVE."""
    scene, params = build_scene("concave_cube"), ControllerParams()
    hand = serial.SerialHand(scene)
    concave_seen = False
    for i, (quat, step) in enumerate(zip(_poses(4), (2.0, 3.0, 4.0, 6.0), strict=True)):
        got = hgjax.simulate_trial(
            "concave_cube", NAME, step, quat=quat, seed=i, params=params, dtype=np.float64
        )
        ref = serial.simulate(
            scene, quat, np.zeros(3), step / 1000, hysteresis_twin, i, params, hand
        )
        where = f"trial {i} ({step:g} mm)"
        assert got.result["outcome"] == ref.outcome.label, where
        assert got.result["n_probes"] == ref.n_probes, where
        np.testing.assert_allclose(got.result["time_s"], ref.time_s, rtol=1e-6, err_msg=where)
        by = [got.probes[got.probes["finger"] == f].sort_values("probe") for f in FINGERS]
        x = np.stack([b[["x", "y", "z"]].to_numpy() for b in by], axis=1)
        np.testing.assert_allclose(x, np.array(ref.contacts), atol=1e-6, err_msg=where)
        concave_seen |= bool((got.probes["phase"] == Phase.CONCAVE).any())
    assert concave_seen, "the law's belief never showed in the record"


def test_a_bad_import_path_and_a_non_controller_are_refused_with_one_line(tmp_path):
    (tmp_path / "mylab_laws.py").write_text("not_a_law = 3\n\ndef factory():\n    pass\n")
    for name, needle in (
        ("no_such_lab.laws:hysteresis", "cannot import 'no_such_lab.laws'"),
        ("mylab_laws:not_a_law", "of type int, not a hgjax.Controller"),
    ):
        sweep = tmp_path / "bad.toml"
        sweep.write_text(SWEEP.replace(NAME, name))
        line = _one_line(_cli(["run", str(sweep), "--plan"]))
        assert f"bad.toml: [defaults]: controllers: '{name}'" in line and needle in line, line
        with pytest.raises(hgjax.UserError, match="not a hgjax.Controller|cannot import"):
            hgjax.run_sweep(sweep)
    with pytest.raises(hgjax.UserError, match="of type tuple, not a hgjax.Controller"):
        hgjax.parse_sweep(SWEEP.replace(NAME, "test_user_controller:not_a_controller"))
    with pytest.raises(hgjax.UserError, match="call it in your module"):
        hgjax.parse_sweep(SWEEP.replace(NAME, "mylab_laws:factory"), base_dir=tmp_path)
    with pytest.raises(hgjax.UserError, match="controller must be a name"):
        hgjax.simulate_trial(controller=3)


BAD_LAWS = """
import jax.numpy as jnp
import hgjax

def _init(params):
    return jnp.bool_(False)

def _dx(sensed):
    return jnp.zeros_like(sensed.x)

flat = hgjax.Controller(_init, lambda s, state, p: (jnp.zeros(3), state))
grows = hgjax.Controller(_init, lambda s, state, p: (_dx(s), (state, state)))
fails = hgjax.Controller(_init, lambda s, state, p: (_dx(s), state.no_such_field))
single = hgjax.Controller(_init, lambda s, state, p: _dx(s))
"""


@pytest.mark.parametrize(
    "name, needle",
    [
        ("convx", "unknown name 'convx' (did you mean 'convex'?); a controller of your own is"),
        (":law", "neither a built-in controller"),
        ("bad_laws:nothing", "module 'bad_laws' has no attribute 'nothing'"),
        ("bad_laws:flat", "displacements must have shape (k, 3), got (3,)"),
        ("bad_laws:grows", "must keep the structure and shapes of init's"),
        ("bad_laws:fails", "update(sensed, state, params) fails (AttributeError"),
        ("bad_laws:single", "update must return (displacements, state)"),
    ],
)
def test_a_controller_that_cannot_run_is_refused_before_anything_runs(tmp_path, name, needle):
    """Its functions are traced once, abstractly, when the sweep is read."""
    (tmp_path / "bad_laws.py").write_text(BAD_LAWS)
    text = SWEEP.replace(f'"{NAME}"', "").replace(", ]", "]")
    text = text.replace("[[experiment]]", f'[[experiment]]\ncontrollers = ["{name}"]')
    with pytest.raises(hgjax.UserError) as err:
        hgjax.parse_sweep(text, "bad.toml", base_dir=tmp_path)
    message = str(err.value)
    assert "\n" not in message and message.startswith("bad.toml: experiment 'concave_cube'")
    assert needle in message, message
