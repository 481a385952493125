"""Physics sensing in a sweep: its own programs, its `held` column, its table in the
report, and a tiny physics sweep run end to end."""

import os
import subprocess
import sys

import numpy as np
import pandas as pd

from hgjax.analysis.report import _held_table
from hgjax.host.columns import result_columns
from hgjax.host.runner import program_groups
from hgjax.host.sweep import expand, parse_sweep
from hgjax.trial import rollout
from scenes.decompose import Coacd

MIXED = """
[defaults]
trials = 1
step_sizes_mm = [4]
orientations_deg = [0]
[[experiment]]
id = "geo"
objects = ["sphere", "concave_cube"]
[[experiment]]
id = "phys"
objects = ["concave_cube", "cube"]
sensing = "physics"
[[experiment]]
id = "fine"
objects = ["concave_cube"]
sensing = {mode = "physics", coacd_threshold = 0.1}
[[experiment]]
id = "geo2"
objects = ["cube"]
"""


def test_geometric_trials_share_one_program_and_physics_ones_get_one_per_object():
    sweep = parse_sweep(MIXED, "mixed.toml")
    trials = expand(sweep)
    groups = program_groups(sweep, trials)
    got = [
        (coacd, sorted(set(zip(rows["experiment"], rows["object"], strict=True))))
        for coacd, rows in groups
    ]
    assert got == [
        (None, [("geo", "concave_cube"), ("geo", "sphere"), ("geo2", "cube")]),
        (Coacd(), [("phys", "concave_cube")]),
        (Coacd(), [("phys", "cube")]),
        (Coacd(threshold=0.1), [("fine", "concave_cube")]),
    ]
    ids = np.concatenate([rows["trial_id"].to_numpy() for _, rows in groups])
    assert sorted(ids) == list(trials["trial_id"])  # every trial once
    for _, rows in groups:  # in expansion order within a program
        assert list(rows["trial_id"]) == sorted(rows["trial_id"])


def _result(n, held):
    zeros = np.zeros(n)
    return rollout.Result(
        outcome=np.zeros(n, np.int32), time_s=zeros, n_probes=np.zeros(n, np.int32),
        recoveries=np.zeros(n, np.int32), force_residual=zeros, moment_residual=zeros,
        spread_steps=zeros, x=np.zeros((n, 2, 3)), n=np.zeros((n, 2, 3)), held=held,
    )  # fmt: skip


def test_held_is_a_column_of_physics_trials_only():
    held = np.array([True, False, True, True])
    cols = result_columns(_result(4, held), 3)
    np.testing.assert_array_equal(cols["held"], held[:3])
    assert "held" not in result_columns(_result(4, None), 4)


def test_the_report_counts_held_grasps_among_done_ones():
    g = pd.DataFrame(
        {
            "controller": ["convex"] * 3 + ["switching"] * 3,
            "success": [True, True, False, True, True, True],
            "held": [True, False, False, True, True, False],
        }
    )
    text = "\n".join(_held_table(g))
    assert "| convex-only | 2 | 1 | 50% |" in text and "| switching | 3 | 2 | 67% |" in text
    assert _held_table(g.drop(columns="held")) == []
    assert _held_table(g.assign(held=np.nan)) == []


TINY_PHYSICS = """
[defaults]
trials = 1
controllers = ["switching"]
step_sizes_mm = [4]
orientations_deg = [0, 45]
[controller]
t_max = 60.0  # not the study's 400 s: the quiet 45-degree trial times out sooner
[sensing]
mode = "physics"
force_noise_n = 0.01
torque_noise_nmm = 0.05
[[experiment]]
id = "cube_physics"
objects = ["cube"]
[[experiment]]
id = "cube"
objects = ["cube"]
sensing = "geometric"
"""


def test_a_tiny_physics_sweep_runs_end_to_end(tmp_path):
    """A physics experiment with the load cells' noise beside its geometric twin, through
    the command: physics trials have `held`, geometric ones none, the report shows it,
    and the noise moves the sensed normals off the noiseless program's (the same
    compiled program: the noise is data)."""
    sweep = tmp_path / "tiny-physics.toml"
    quiet = tmp_path / "quiet-physics.toml"
    sweep.write_text(TINY_PHYSICS)
    quiet.write_text(TINY_PHYSICS.replace("force_noise_n = 0.01\ntorque_noise_nmm = 0.05\n", ""))
    env = {**os.environ, "HGJAX_CACHE": str(tmp_path / "cache")}
    tables = {}
    for path in (sweep, quiet):
        out = tmp_path / path.stem
        done = subprocess.run(
            [sys.executable, "-m", "hgjax.cli", "run", str(path), "--out", str(out),
             "--no-pictures", "--no-progress"],
            capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        tables[path.stem] = pd.read_parquet(out / "trials.parquet")
    table = tables["tiny-physics"]
    physics = table["experiment"] == "cube_physics"  # the geometric twin has no load cell:
    assert table.loc[physics, "held"].notna().all()
    assert table.loc[~physics, "held"].isna().all()
    assert not table.loc[physics & ~table["success"], "held"].astype(bool).any()
    assert "### Held" in (tmp_path / "tiny-physics" / "report.md").read_text()

    def finals(kind: str):
        columns = [f"{kind}_{finger}_{axis}" for finger in "rl" for axis in "xyz"]
        return [
            t.loc[t["experiment"] == "cube_physics", columns].to_numpy().reshape(-1, 2, 3)
            for t in (table, tables["quiet-physics"])
        ]

    normals, contacts = finals("normal"), finals("contact")
    tilt = np.degrees(np.arccos(np.clip(np.sum(normals[0] * normals[1], axis=-1), -1, 1)))
    # Where a search ends at the same contacts with and without the noise, the noise only
    # tilts the sensed normals (σ 0.01 N on a ~1 N press: about half a degree); elsewhere
    # it sent the search another way (on this machine the 45° trial: done at another
    # contact with it, timed out without), and the normals belong to other faces.
    same = np.all(np.linalg.norm(contacts[0] - contacts[1], axis=-1) < 1e-3, axis=1)
    assert same.any(), contacts
    assert 0.05 < tilt[same].max() < 10, tilt
    pd.testing.assert_frame_equal(table[~physics], tables["quiet-physics"][~physics])
