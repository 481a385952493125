"""Sensitivity sweeps: one change per experiment, the effect and its interval."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from scipy import stats as sps

from hgjax.analysis import sensitivity
from hgjax.analysis.report import write_report
from hgjax.errors import UserError
from hgjax.host.sweep import load_sweep, parse_sweep

HEAD = "[defaults]\ntrials = 2\nstep_sizes_mm = [2]\norientations_deg = [0]\n"


def _sweep(*experiments: str):
    body = "".join(f'[[experiment]]\nid = "{e}"\n' + extra for e, extra in experiments)
    return parse_sweep(HEAD + body, "s.toml")


BASE = ("baseline", 'objects = ["concave_cube"]\n')


def test_each_experiment_names_the_one_thing_it_changes():
    sweep = _sweep(
        BASE,
        ("t", 'objects = ["concave_cube"]\ncontroller = {tau_f = 0.2}\n'),
        ("a", 'objects = ["concave_cube"]\ncontroller = {a1 = 1e-5, a2 = 1e-5}\n'),
        ("n", 'objects = ["concave_cube"]\nsensing = {noise_deg = 3}\n'),
        ("r", 'objects = ["concave_cube(rim_mm=25)"]\n'),
    )
    got = {v.experiment: v for v in sensitivity.variations(sweep) if v.experiment != "baseline"}
    assert got["t"] == ("t", "tau_f", 0.2, 0.1)
    assert got["a"] == ("a", "a1 = a2", 1e-5, 2e-5)
    assert got["n"].parameter == "noise_deg" and got["n"].value == pytest.approx(3.0)
    assert got["r"] == ("r", "concave_cube rim_mm", 25.0, 27.4)
    # The baseline stands in every panel, at each parameter's default.
    base = [v for v in sensitivity.variations(sweep) if v.experiment == "baseline"]
    assert {v.parameter for v in base} == {v.parameter for v in got.values()}


@pytest.mark.parametrize(
    "extra, message",
    [
        ('objects = ["concave_cube"]\n', "changes nothing"),
        ('objects = ["concave_cube"]\ncontroller = {tau_f = 0.2, tau_m = 0.01}\n', "tau_f, tau_m"),
        ('objects = ["concave_cube"]\ntrials = 3\n', "differs from 'baseline' in trials"),
        ('objects = ["cube"]\n', "differs from 'baseline' in objects"),
        ('objects = ["concave_cube", "cube"]\n', "one built-in object"),
    ],
)
def test_more_or_less_than_one_change_is_refused(extra, message):
    with pytest.raises(UserError, match=message):
        sensitivity.variations(_sweep(BASE, ("x", extra)))


def test_no_baseline_is_refused():
    sweep = _sweep(("x", 'objects = ["cube"]\n'))
    assert not sensitivity.is_sensitivity_sweep(sweep)
    with pytest.raises(UserError, match="no experiment with id 'baseline'"):
        sensitivity.variations(sweep)


def _wilson(k, n):
    ci = sps.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return ci.low, ci.high


@pytest.mark.parametrize("counts", [(18, 20, 4, 20), (5, 30, 9, 30), (20, 20, 0, 20)])
def test_effect_interval_is_newcombes_from_wilson_intervals(counts):
    """Newcombe's hybrid score interval, built here from scipy's Wilson intervals."""
    s1, n1, s2, n2 = counts
    trials = pd.DataFrame(
        {
            "experiment": "baseline",
            "controller": ["switching"] * n1 + ["convex"] * n2,
            "success": [True] * s1 + [False] * (n1 - s1) + [True] * s2 + [False] * (n2 - s2),
        }
    )
    v = sensitivity.Variation("baseline", "tau_f", 0.1, 0.1)
    row = sensitivity.effects(trials, [v]).iloc[0]
    p1, p2 = s1 / n1, s2 / n2
    (l1, u1), (l2, u2) = _wilson(s1, n1), _wilson(s2, n2)
    assert row["diff"] == pytest.approx(p1 - p2)
    assert row["lo"] == pytest.approx(p1 - p2 - math.hypot(p1 - l1, u2 - p2), abs=1e-9)
    assert row["hi"] == pytest.approx(p1 - p2 + math.hypot(u1 - p1, p2 - l2), abs=1e-9)


def test_the_shipped_sensitivity_sweep_changes_one_thing_per_experiment():
    sweep = load_sweep(Path(__file__).resolve().parent.parent / "sweeps" / "sensitivity.toml")
    found = sensitivity.variations(sweep)
    assert {v.parameter for v in found} == {
        "tau_f", "tau_m", "a1 = a2", "recovery_attempts", "noise_deg",
        "concave_cube rim_mm", "concave_cube depth_mm",
    }  # fmt: skip
    assert len(found) == len(sweep.experiments) - 1 + 7


def test_the_report_of_a_sensitivity_run_has_its_figure_and_table(tmp_path):
    text = HEAD + "".join(
        f'[[experiment]]\nid = "{e}"\n{extra}'
        for e, extra in (BASE, ("tau", 'objects = ["concave_cube"]\ncontroller = {tau_m = 0.01}\n'))
    )
    rng = np.random.default_rng(0)
    rows = []
    for exp in ("baseline", "tau"):
        for ctrl, p in (("convex", 0.3), ("switching", 0.8)):
            for k in range(20):
                ok = bool(rng.random() < p)
                rows.append(
                    dict(experiment=exp, object="concave_cube", scale=1.0, controller=ctrl,
                         step_size_mm=2.0, orientation_deg=0.0, seed=k, trial=k, success=ok,
                         outcome="done" if ok else "timeout_cycling", time_s=10.0, n_probes=4)
                )  # fmt: skip
    pd.DataFrame(rows).to_parquet(tmp_path / "trials.parquet")
    (tmp_path / "sweep.toml").write_text(text)
    md = write_report(tmp_path).read_text()
    assert "## Sensitivity" in md and "![sensitivity](sensitivity.png)" in md
    table = pd.read_csv(tmp_path / "sensitivity.csv")
    assert list(table["parameter"]) == ["tau_m", "tau_m"]
    assert list(table["baseline"]) == [True, False]
    with Image.open(tmp_path / "sensitivity.png") as png:  # a figure drawn, not a blank
        assert png.format == "PNG" and min(png.size) > 300
        ink = (np.asarray(png.convert("L")) < 128).mean()
    assert ink > 0.01, ink
