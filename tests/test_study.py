"""The study's findings checked on synthetic trials whose answer is known."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from hgjax.analysis.report import render_report, write_report
from hgjax.analysis.stats import all_stats, chi2_steps
from hgjax.analysis.study import FINDINGS, study_rows

ORIENTATIONS = [0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0]


def cell(experiment, controller, successes, n, obj="cube", scale=1.0, step=2.0, **kw):
    """n trials of one cell, the first `successes` of them successful."""
    rng = np.random.default_rng(len(experiment) + 7 * successes + n)
    ok = np.arange(n) < successes
    return pd.DataFrame(
        {
            "experiment": experiment,
            "object": obj,
            "scale": scale,
            "controller": controller,
            "step_size_mm": step,
            "orientation_deg": kw.get("orientation", np.nan),
            "success": ok,
            "outcome": np.where(ok, "done", kw.get("fail", "timeout_cycling")),
            "time_s": kw.get("time_s", 100.0) + rng.normal(0, 5, n),
            "n_probes": 10,
        }
    )


def trials(*cells):
    return pd.concat(cells, ignore_index=True)


def by_id(df):
    return {r["id"]: r for r in study_rows(df)}


def test_concave_cube_far_ahead_holds_with_fishers_p():
    df = trials(
        cell("concave_cube", "switching", 18, 20, "concave_cube"),
        cell("concave_cube", "convex", 2, 20, "concave_cube"),
    )
    rows = by_id(df)
    assert set(rows) == {"concave_cube_ahead", "concave_cube_step_size"}
    row = rows["concave_cube_ahead"]
    assert row["holds"] is True
    assert row["p"] == pytest.approx(sps.fisher_exact([[18, 2], [2, 18]]).pvalue, rel=1e-12)
    assert row["hgjax"] == "convex-only 10% (2/20), switching 90% (18/20)"
    assert row["values"] == {"rate_convex": 0.1, "rate_switching": 0.9}
    # One step size: the χ² across step sizes cannot be run.
    step = rows["concave_cube_step_size"]
    assert step["holds"] is None and step["hgjax"].startswith("not run")


def test_sphere_with_equal_rates_is_alike():
    df = trials(cell("sphere", "convex", 10, 20, "sphere"), cell("sphere", "switching", 10, 20))
    (row,) = study_rows(df)
    assert row["id"] == "sphere_alike" and row["holds"] is True and row["p"] == 1.0


def reversed_cylinder():
    """Convex-only wins everywhere and is faster: the study's cylinder turned around."""
    cells = []
    for o in ORIENTATIONS:
        for step in (2.0, 4.0):
            common = {"obj": "capped_cylinder", "step": step, "orientation": o}
            cells.append(cell("cylinder", "convex", 9, 10, time_s=50.0, **common))
            cells.append(cell("cylinder", "switching", 1, 10, time_s=150.0, **common))
    return trials(*cells)


def test_reversed_cylinder_does_not_hold():
    rows = by_id(reversed_cylinder())
    assert list(rows) == [
        "cylinder_ahead",
        "cylinder_faster",
        "cylinder_low_angles",
        "cylinder_high_angles",
    ]
    assert all(r["holds"] is False for r in rows.values()), rows
    assert all(r["p"] < 0.05 for r in rows.values())
    faster = rows["cylinder_faster"]
    assert faster["test"].startswith("ANOVA, controller F = ")
    assert faster["values"]["time_mean_convex"] < faster["values"]["time_mean_switching"]
    low = rows["cylinder_low_angles"]
    assert low["hgjax"] == "convex-only 90% (54/60), switching 10% (6/60)"


def test_cylinder_without_high_angles_is_not_run():
    df = reversed_cylinder()
    row = by_id(df[df["orientation_deg"] < 50])["cylinder_high_angles"]
    assert row["hgjax"] == "not run (no trials at 60–90°)"
    assert row["holds"] is None and row["p"] is None and row["test"] == "–"


def test_missing_experiments_leave_their_rows_out():
    df = trials(cell("sphere", "convex", 10, 20, "sphere"), cell("mine", "convex", 3, 5))
    assert [r["id"] for r in study_rows(df)] == ["sphere_alike"]
    assert study_rows(df[df["experiment"] == "mine"]) == []
    assert {f.experiment for f in FINDINGS} == {
        "sphere",
        "cube",
        "cylinder",
        "concave_cube",
        "size",
        "random_pose",
    }


def test_missing_controller_is_not_run():
    df = cell("concave_cube", "convex", 2, 20, "concave_cube")
    for row in study_rows(df):
        assert row["hgjax"] == "not run (no switching trials)", row
        assert row["holds"] is None and row["p"] is None


def test_step_size_matters_for_each_controller():
    cells = []
    for c in ("convex", "switching"):
        cells += [cell("concave_cube", c, 18, 20, "concave_cube", step=2.0)]
        cells += [cell("concave_cube", c, 3, 20, "concave_cube", step=8.0)]
    df = trials(*cells)
    row = by_id(df)["concave_cube_step_size"]
    chi = chi2_steps(df)
    assert row["holds"] is True
    assert row["p"] == max(chi["convex"]["p"], chi["switching"]["p"])
    assert "(p < 0.05)" in row["hgjax"]


def test_convex_better_at_half_size_pools_the_other_sizes():
    df = trials(
        cell("size", "convex", 15, 20, "concave_cube", scale=0.5),
        cell("size", "switching", 19, 20, "concave_cube", scale=0.5),
        cell("size", "convex", 3, 20, "concave_cube", scale=1.5),
        cell("size", "switching", 18, 20, "concave_cube", scale=1.5),
        cell("concave_cube", "convex", 2, 20, "concave_cube"),
        cell("concave_cube", "switching", 12, 20, "concave_cube"),
    )
    rows = by_id(df)
    small = rows["size_convex_small"]
    assert small["holds"] is True
    assert small["p"] == pytest.approx(sps.fisher_exact([[15, 5], [5, 35]]).pvalue, rel=1e-12)
    assert small["hgjax"] == "convex-only ×0.5 75% (15/20), ×1 10% (2/20), ×1.5 15% (3/20)"
    assert small["test"] == "Fisher, ×0.5 vs ×1, ×1.5 pooled"
    assert rows["size_1.5_ahead"]["holds"] is True
    assert rows["size_0.5_ahead"]["holds"] is False  # 15/20 vs 19/20: not significant
    # Without the concave_cube experiment, ×0.5 is set against ×1.5 alone.
    alone = by_id(df[df["experiment"] == "size"])["size_convex_small"]
    assert alone["test"] == "Fisher, ×0.5 vs ×1.5 pooled"


def test_random_pose_equilibria_share():
    eq = dict(obj="concave_cube", fail="timeout_equilibrium")
    df = trials(
        cell("random_pose", "convex", 2, 10, **eq),  # 8 equilibria
        cell("random_pose", "switching", 8, 10, obj="concave_cube", fail="lost_contact"),
        cell("random_pose", "convex", 5, 10, "capped_cylinder"),
        cell("random_pose", "switching", 10, 10, "capped_cylinder"),
    )
    rows = by_id(df)
    share = rows["random_pose_concave_cube_equilibria"]
    assert share["holds"] is True and share["p"] is None and share["test"] == "–"
    assert share["hgjax"] == "80% of 10 failures (convex-only 100% of 8, switching 0% of 2)"
    assert share["values"]["equilibrium_share"] == 0.8
    assert rows["random_pose_cylinder_ahead"]["holds"] is True  # 10/10 vs 5/10: p = 0.033
    assert rows["random_pose_concave_cube_ahead"]["holds"] is True  # 8/10 vs 2/10: p = 0.023


def test_rendered_section():
    df = trials(
        reversed_cylinder(),
        cell("sphere", "convex", 10, 20, "sphere"),
        cell("sphere", "switching", 10, 20, "sphere"),
    )
    md = render_report(df, all_stats(df), [])
    assert "| finding | study | hgjax | test | p | holds |" in md
    assert "same direction and the same significance verdict at α = 0.05" in md
    assert "1 of 5 findings checked hold." in md
    assert md.index("## Overview") < md.index("## Against the study")
    assert md.index("## Against the study") < md.index("## Experiment `sphere`")
    line = next(x for x in md.splitlines() if x.startswith("| `sphere`"))
    assert line.endswith("| 1 | yes |")
    assert "| no |" in md
    mine = trials(cell("mine", "convex", 3, 5), cell("mine", "switching", 3, 5))
    assert "Against the study" not in render_report(mine, all_stats(mine), [])


def test_write_report_writes_study_json(tmp_path):
    df = trials(
        cell("concave_cube", "switching", 18, 20, "concave_cube"),
        cell("concave_cube", "convex", 2, 20, "concave_cube"),
        cell("concave_cube", "switching", 8, 20, "concave_cube", step=8.0),
        cell("concave_cube", "convex", 1, 20, "concave_cube", step=8.0),
    )
    df.to_parquet(tmp_path / "trials.parquet")
    md = write_report(tmp_path).read_text()

    def no_nan(name):
        raise AssertionError(f"study.json holds {name}")

    rows = json.loads((tmp_path / "study.json").read_text(), parse_constant=no_nan)
    assert [r["id"] for r in rows] == ["concave_cube_ahead", "concave_cube_step_size"]
    assert set(rows[0]) == {
        "id",
        "experiment",
        "claim",
        "study",
        "hgjax",
        "test",
        "p",
        "holds",
        "values",
    }
    assert "## Against the study" in md and "findings checked hold" in md
    assert not list(tmp_path.glob(".*tmp"))
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert set(stats) == {"concave_cube"}  # stats.json keyed by experiment id as before
