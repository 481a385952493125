"""Statistics against values computed by hand on small tables."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from hgjax.analysis import stats


def trials(cells, **defaults):
    """A trials frame from (fields, n_success, n_failure) cells.

    Args:
        cells: iterable of (dict of column values, successes, failures).
        defaults: column values shared by every row.
    """
    base = {
        "experiment": "sphere",
        "object": "sphere",
        "scale": 1.0,
        "controller": "convex",
        "step_size_mm": 5.0,
        "orientation_deg": np.nan,
        "seed": 0,
        "outcome": None,
        "time_s": 10.0,
        "n_probes": 5,
        "force_residual": 0.0,
        "moment_residual": 0.0,
    }
    base.update(defaults)
    rows = []
    for fields, ok, bad in cells:
        for k in range(ok + bad):
            r = {**base, **fields, "trial": k, "success": k < ok}
            r["outcome"] = "done" if k < ok else fields.get("fail_outcome", "timeout_cycling")
            r.pop("fail_outcome", None)
            rows.append(r)
    return pd.DataFrame(rows)


def fisher_by_hand(a, b, c, d):
    """Two-sided Fisher p: sum of hypergeometric tables no likelier than the observed."""
    r1, c1, n = a + b, a + c, a + b + c + d

    def prob(x):
        return math.comb(r1, x) * math.comb(n - r1, c1 - x) / math.comb(n, c1)

    p_obs = prob(a)
    xs = range(max(0, c1 - (n - r1)), min(r1, c1) + 1)
    return sum(prob(x) for x in xs if prob(x) <= p_obs * (1 + 1e-7))


def test_fisher_matches_hypergeometric_by_hand():
    df = trials([({"controller": "switching"}, 8, 2), ({"controller": "convex"}, 1, 5)])
    res = stats.fisher_controller(df)
    assert res["table"] == [[8, 2], [1, 5]]
    assert res["odds_ratio"] == pytest.approx(8 * 5 / (2 * 1))
    assert res["p"] == pytest.approx(fisher_by_hand(8, 2, 1, 5), rel=1e-12)
    assert res["note"] is None


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 12), min_size=4, max_size=4))
def test_fisher_by_hand_on_random_tables(t):
    a, b, c, d = t
    df = trials([({"controller": "switching"}, a, b), ({"controller": "convex"}, c, d)])
    assert stats.fisher_controller(df)["p"] == pytest.approx(fisher_by_hand(a, b, c, d), rel=1e-9)


@pytest.mark.parametrize(
    "cells",
    [
        [({"controller": "switching"}, 5, 0), ({"controller": "convex"}, 4, 0)],  # no failure
        [({"controller": "switching"}, 5, 3)],  # convex missing
    ],
)
def test_fisher_degenerate_table_reports_p_one(cells):
    res = stats.fisher_controller(trials(cells))
    assert res["p"] == 1.0 and res["odds_ratio"] is None and not res["tested"]
    assert "degenerate" in res["note"]


def test_chi2_statistic_from_expected_counts_by_hand():
    obs = np.array([[9, 1], [6, 4], [2, 8]])  # step size × (success, failure)
    steps = zip([1.0, 5.0, 10.0], obs, strict=True)
    df = trials([({"step_size_mm": s}, ok, bad) for s, (ok, bad) in steps])
    res = stats.chi2_steps(df)["convex"]
    expected = obs.sum(1, keepdims=True) * obs.sum(0, keepdims=True) / obs.sum()
    chi2 = ((obs - expected) ** 2 / expected).sum()
    assert res["statistic"] == pytest.approx(chi2, rel=1e-12)
    assert res["dof"] == 2
    assert res["p"] == pytest.approx(sps.chi2.sf(chi2, 2), rel=1e-12)
    assert res["table"] == obs.tolist()
    assert res["min_expected"] == pytest.approx(expected.min())


def test_chi2_two_steps_is_uncorrected_pearson():
    obs = np.array([[7, 3], [2, 8]])
    steps = zip([1.0, 9.0], obs, strict=True)
    df = trials([({"step_size_mm": s}, ok, bad) for s, (ok, bad) in steps])
    expected = obs.sum(1, keepdims=True) * obs.sum(0, keepdims=True) / obs.sum()
    chi2 = ((obs - expected) ** 2 / expected).sum()
    assert stats.chi2_steps(df)["convex"]["statistic"] == pytest.approx(chi2)


@pytest.mark.parametrize("ok,bad,word", [(5, 0, "failure"), (0, 5, "success")])
def test_chi2_skips_all_zero_column(ok, bad, word):
    df = trials([({"step_size_mm": 1.0}, ok, bad), ({"step_size_mm": 2.0}, ok, bad)])
    res = stats.chi2_steps(df)["convex"]
    assert res["p"] is None and word in res["note"]


def test_chi2_single_step_size_skipped():
    res = stats.chi2_steps(trials([({}, 3, 2)]))["convex"]
    assert res["p"] is None and "single step" in res["note"]


def balanced_two_way(rng, reps=3):
    """Controller (2) × step size (3), `reps` trials a cell, random times."""
    rows, y = [], np.empty((2, 3, reps))
    for i, c in enumerate(["convex", "switching"]):
        for j, s in enumerate([1.0, 4.0, 8.0]):
            y[i, j] = rng.normal(20 + 5 * i + 3 * j + (i * j == 2) * 4, 2.0, reps)
            rows += [{"controller": c, "step_size_mm": s, "time_s": t} for t in y[i, j]]
    df = trials([(r, 1, 0) for r in rows])
    return df, y


def test_two_way_anova_f_from_sums_of_squares_by_hand():
    df, y = balanced_two_way(np.random.default_rng(3))
    a_n, b_n, r = y.shape
    grand, cell = y.mean(), y.mean(axis=2)
    a_mean, b_mean = y.mean(axis=(1, 2)), y.mean(axis=(0, 2))
    ss_a = b_n * r * ((a_mean - grand) ** 2).sum()
    ss_b = a_n * r * ((b_mean - grand) ** 2).sum()
    ss_ab = r * ((cell - a_mean[:, None] - b_mean[None, :] + grand) ** 2).sum()
    ss_e = ((y - cell[..., None]) ** 2).sum()
    df_e = a_n * b_n * (r - 1)
    ms_e = ss_e / df_e
    want = {
        "controller": (ss_a, a_n - 1),
        "step_size": (ss_b, b_n - 1),
        "controller:step_size": (ss_ab, (a_n - 1) * (b_n - 1)),
    }

    res = stats.anova_time(df)
    assert res["error"] is None
    assert res["formula"] == "time_s ~ C(controller) * C(step_size)"
    assert set(res["terms"]) == set(want)
    assert res["residual"]["df"] == df_e
    assert res["residual"]["sum_sq"] == pytest.approx(ss_e)
    for term, (ss, dof) in want.items():
        got = res["terms"][term]
        f = (ss / dof) / ms_e
        assert got["df"] == dof
        assert got["sum_sq"] == pytest.approx(ss, rel=1e-9), term
        assert got["F"] == pytest.approx(f, rel=1e-9), term
        assert got["p"] == pytest.approx(sps.f.sf(f, dof, df_e), rel=1e-9), term


def grid(orients=(0.0, 45.0, 90.0), reps=2, **defaults):
    rng = np.random.default_rng(0)
    cells = [
        (
            {
                "controller": c,
                "step_size_mm": s,
                "orientation_deg": o,
                "time_s": float(rng.uniform(5, 50)),
            },
            1,
            reps - 1,
        )
        for c in ("convex", "switching")
        for s in (1.0, 5.0)
        for o in orients
    ]
    df = trials(cells, **defaults)
    df["time_s"] += rng.normal(0, 1, len(df))
    return df


def test_three_way_anova_with_orientation_has_all_interactions():
    res = stats.anova_time(grid())
    assert res["error"] is None
    assert res["formula"] == "time_s ~ C(controller) * C(step_size) * C(orientation)"
    assert "controller:step_size:orientation" in res["terms"]
    assert len(res["terms"]) == 7


def test_object_factor_enters_as_main_effect():
    df = pd.concat([grid(scale=1.5, object="concave_cube"), grid(scale=0.5, object="concave_cube")])
    res = stats.anova_time(df)
    assert res["error"] is None
    assert res["formula"].endswith("* C(orientation) + C(object)")
    assert res["terms"]["object"]["df"] == 1
    no_orient = pd.concat(
        [grid(orients=(np.nan,), object="cube"), grid(orients=(np.nan,), object="capped_cylinder")]
    )
    assert stats.anova_time(no_orient)["formula"] == (
        "time_s ~ C(controller) * C(step_size) + C(object)"
    )


def test_anova_singular_or_too_small_design_reports_error():
    df = grid()
    empty_cell = (
        (df["controller"] == "convex")
        & (df["step_size_mm"] == 1.0)
        & (df["orientation_deg"] == 45.0)
    )
    assert "singular" in stats.anova_time(df[~empty_cell])["error"]
    assert "too few" in stats.anova_time(grid(reps=1))["error"]
    one_level = trials([({}, 3, 1)])
    assert stats.anova_time(one_level)["error"]


def _formula_frame(df):
    """The ANOVA's factors as the strings patsy read before `stats._design` built the
    matrix itself."""
    return pd.DataFrame(
        {
            "time_s": df["time_s"].astype(float).to_numpy(),
            "controller": df["controller"].astype(str).to_numpy(),
            "step_size": df["step_size_mm"].map("{:g}".format).to_numpy(),
            "orientation": df["orientation_deg"].map("{:g}".format).to_numpy(),
            "object": stats.body_labels(df).to_numpy(),
        }
    )


def _design_cases():
    """Designs whose level orders are not the order of their values as numbers (10
    before 2, 1.5 before 10), an object factor, a NaN orientation, three crossed factors
    with an extra main effect, an unbalanced one, two factors of three levels."""
    two = pd.concat(
        [
            grid(orients=(0.0, 15.0, 90.0), scale=1.5, object="concave_cube"),
            grid(orients=(0.0, 15.0, 90.0), scale=0.5, object="concave_cube"),
        ]
    )
    two["step_size_mm"] = two["step_size_mm"].map({1.0: 10.0, 5.0: 2.0})
    steps = trials([({"step_size_mm": s}, 2, 1) for s in (10.0, 2.0, 1.5)])
    steps["time_s"] = np.random.default_rng(1).uniform(1, 9, len(steps))
    objects = pd.concat(
        [grid(orients=(np.nan,), object="cube"), grid(orients=(np.nan,), object="capped_cylinder")]
    )
    rng = np.random.default_rng(2)
    unbalanced = grid(reps=4).sample(frac=0.8, random_state=3)
    unbalanced["time_s"] = rng.gamma(3, 10, len(unbalanced))
    # Interactions of factors of three levels each: columns in patsy's order, not only
    # the right ones.
    three = trials(
        [
            ({"controller": c, "step_size_mm": s}, 2, 1)
            for c in ("convex", "mine", "switching")
            for s in (1.0, 5.0, 12.0)
        ]
    )
    three["time_s"] = rng.uniform(5, 50, len(three))
    return [two, steps, objects, unbalanced, three]


def test_design_is_patsys_design_of_the_strings():
    """`stats._design`'s matrix, built from the factors' codes, is the one patsy builds
    from the formula and the levels' names, bit for bit and column for column."""
    import statsmodels.formula.api as smf

    for d in _design_cases():
        design = stats._design(d)
        ref = smf.ols(design.formula, data=_formula_frame(d))
        np.testing.assert_array_equal(design.exog, ref.exog)
        np.testing.assert_array_equal(design.y, ref.endog)
        # Each term's columns are the ones patsy names after it.
        names = ref.data.xnames
        for term, cols in zip(design.terms, design.columns, strict=True):
            want = [i for i, n in enumerate(names) if n.count(":") == len(term) - 1]
            want = [i for i in want if all(f"C({f})[" in names[i] for f in term)]
            assert list(range(cols.start, cols.stop)) == want, term


def test_anova_is_statsmodels_anova_lm_of_the_formula():
    """`anova_time` (OLS on the design matrix, `_type2`) gives statsmodels'
    `anova_lm(typ=2)` of the formula's model, to the last digit."""
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    for d in _design_cases():
        res = stats.anova_time(d)
        assert res["error"] is None
        model = smf.ols(res["formula"], data=_formula_frame(d)).fit()
        table = anova_lm(model, typ=2)
        want = {
            str(t).replace("C(", "").replace(")", ""): [row["df"], row["sum_sq"], row["F"]]
            + [row["PR(>F)"]]
            for t, row in table.iterrows()
        }
        residual = want.pop("Residual")
        assert list(res["terms"]) == list(want)
        for t, v in res["terms"].items():
            assert [v["df"], v["sum_sq"], v["F"], v["p"]] == want[t], t
        assert [res["residual"]["df"], res["residual"]["sum_sq"]] == residual[:2]


@pytest.mark.parametrize("seed", range(4))
def test_rank_from_singular_values_is_numpys(seed):
    rng = np.random.default_rng(seed)
    for rank in (0, 1, 3, 7):
        m = rng.normal(size=(40, rank)) @ rng.normal(size=(rank, 7))
        if seed % 2:
            m = np.hstack([m, np.zeros((40, 2))])  # the empty cell's zero columns
        s = np.linalg.svd(m, compute_uv=False)
        assert stats._rank(s, m.shape) == np.linalg.matrix_rank(m) == rank


def test_anova_constant_time_gives_none_not_nan():
    df = grid()
    df["time_s"] = 400.0
    res = stats.anova_time(df)
    json.dumps(res, allow_nan=False)


def test_summary_table_matches_numpy():
    rng = np.random.default_rng(1)
    df = pd.concat([grid(), trials([({"controller": "switching", "time_s": 3.0}, 1, 0)])])
    df["time_s"] = rng.uniform(1, 100, len(df))
    df["n_probes"] = rng.integers(1, 50, len(df))
    out = stats.summary_table(df)
    assert out["n"].sum() == len(df)
    nan_rows = out[out["orientation_deg"].isna()]
    assert len(nan_rows) == 1 and nan_rows["n"].iloc[0] == 1  # NaN orientation kept
    assert np.isnan(nan_rows["time_sd"].iloc[0])
    for _, row in out.dropna(subset=["orientation_deg"]).iterrows():
        sel = df[
            (df["controller"] == row["controller"])
            & (df["step_size_mm"] == row["step_size_mm"])
            & (df["orientation_deg"] == row["orientation_deg"])
        ]
        t = sel["time_s"].to_numpy()
        assert row["n"] == len(sel)
        assert row["successes"] == sel["success"].sum()
        assert row["success_rate"] == pytest.approx(sel["success"].mean())
        assert row["time_mean"] == pytest.approx(np.mean(t))
        assert row["time_sd"] == pytest.approx(np.std(t, ddof=1))
        assert row["n_probes_mean"] == pytest.approx(np.mean(sel["n_probes"]))


def test_failure_breakdown_equilibrium_share():
    df = trials(
        [
            ({"controller": "convex", "fail_outcome": "timeout_equilibrium"}, 2, 3),
            ({"controller": "convex", "fail_outcome": "unreachable"}, 0, 1),
            ({"controller": "switching", "fail_outcome": "lost_contact"}, 4, 2),
        ]
    )
    res = stats.failure_breakdown(df)
    assert res["n_failures"] == 6
    assert res["by_outcome"] == {"lost_contact": 2, "timeout_equilibrium": 3, "unreachable": 1}
    assert res["equilibrium_share"] == pytest.approx(3 / 6)
    assert res["unreachable"] == 1
    assert res["by_controller"]["convex"]["equilibrium_share"] == pytest.approx(3 / 4)
    assert res["by_controller"]["switching"]["equilibrium_share"] == 0.0
    assert stats.failure_breakdown(trials([({}, 3, 0)]))["equilibrium_share"] is None


def test_experiment_stats_is_json_and_all_stats_keys():
    sphere = trials([({"controller": "switching"}, 5, 0), ({"controller": "convex"}, 5, 0)])
    cube = grid(experiment="cube", object="cube")
    res = stats.all_stats(pd.concat([sphere, cube]))
    assert set(res) == {"sphere", "cube"}
    text = json.dumps(res, allow_nan=False)
    assert json.loads(text)["cube"]["orientations"] == [0.0, 45.0, 90.0]
    assert res["sphere"]["fisher"]["p"] == 1.0
    assert res["sphere"]["success"]["convex"] == {"n": 5, "successes": 5, "rate": 1.0}


def test_paired_outcomes_count_pairs_and_match_an_exact_binomial_test():
    """Pairs by pose: trial k of each controller. Successes: convex trials 0-3 of 10,
    switching 0-8, so pairs 4-8 only switching, none only convex."""
    df = pd.concat(
        [trials([({"controller": "convex"}, 4, 6)]), trials([({"controller": "switching"}, 9, 1)])]
    )
    res = stats.paired_outcomes(df)
    assert (res["pairs"], res["switching_only"], res["convex_only"]) == (10, 5, 0)
    # Alike: same outcome and probes — the 4 both won and the 1 both lost.
    assert res["alike"] == 5
    # McNemar's exact test is the binomial test of the discordant pairs against 1/2.
    assert res["p"] == pytest.approx(sps.binomtest(0, 5, 0.5).pvalue)
    assert stats.paired_outcomes(df[df["controller"] == "convex"])["p"] is None
    same = pd.concat([trials([({"controller": c}, 3, 2)]) for c in ("convex", "switching")])
    assert stats.paired_outcomes(same) == {
        "pairs": 5, "alike": 5, "switching_only": 0, "convex_only": 0, "p": None
    }  # fmt: skip
