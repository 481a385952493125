"""Statistics of a sweep, per experiment, as the study reported them.

Pure functions of a trials DataFrame (one row per trial, the columns of SPEC §5). Every
result is plain Python — ints, floats, str, lists, dicts, with NaN and ±inf turned into
None — so it goes straight into `stats.json`.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.multitest import multipletests

from hgjax.names import CONTROLLERS, CONVEX, SWITCHING, Outcome

CELL_KEYS = ["experiment", "object", "scale", "controller", "step_size_mm", "orientation_deg"]
REQUIRED_COLUMNS = (*CELL_KEYS, "success", "outcome", "time_s", "n_probes")
# The study's order of experiments; reports follow it, unknown ids after, sorted.
STUDY_ORDER = ("sphere", "cube", "cylinder", "concave_cube", "size", "random_pose")
ALPHA = 0.05
EQUILIBRIUM = Outcome.TIMEOUT_EQUILIBRIUM.label
UNREACHABLE = Outcome.UNREACHABLE.label


def summary_table(df: pd.DataFrame) -> pd.DataFrame:
    """Success and running time per cell of the sweep.

    Args:
        df: trials, one row per trial.

    Returns:
        One row per (experiment, object, scale, controller, step_size_mm,
        orientation_deg) — a NaN orientation is its own level — with columns n,
        successes, success_rate, time_mean, time_sd (ddof=1, NaN for a single trial)
        and n_probes_mean.
    """
    d = df.assign(success=df["success"].astype(bool))
    g = d.groupby(CELL_KEYS, dropna=False, sort=True)
    out = g.agg(
        n=("success", "size"),
        successes=("success", "sum"),
        time_mean=("time_s", "mean"),
        time_sd=("time_s", lambda t: t.std(ddof=1)),
        n_probes_mean=("n_probes", "mean"),
    ).reset_index()
    out["successes"] = out["successes"].astype(int)
    out.insert(out.columns.get_loc("successes") + 1, "success_rate", out["successes"] / out["n"])
    return out


def body_labels(df: pd.DataFrame) -> pd.Series:
    """Object name with its scale where it is not 1, e.g. 'concave_cube x1.5'.

    The `size` experiment has one object name at two scales, so the object factor
    must be the (object, scale) pair, not the name alone.
    """
    pairs = pd.MultiIndex.from_arrays([df["object"].astype(str), df["scale"].astype(float)])
    codes, uniques = pairs.factorize()  # a label per pair, not per row: 15k rows are slow
    labels = [o if math.isclose(s, 1.0) else f"{o} x{s:g}" for o, s in uniques]
    return pd.Series(np.array(labels, dtype=object)[codes], index=df.index, dtype=object)


def experiment_order(experiments: Any) -> list[str]:
    """Distinct experiment ids, the study's first in its order, others sorted after."""
    present = set(map(str, experiments))
    return [e for e in STUDY_ORDER if e in present] + sorted(present - set(STUDY_ORDER))


def has_orientation(df: pd.DataFrame) -> bool:
    """Whether orientation is a factor: more than one non-NaN level."""
    return df["orientation_deg"].dropna().nunique() > 1


def controllers_in(df: pd.DataFrame) -> list[str]:
    """Controllers present, the study's two first, others after in sorted order."""
    present = set(df["controller"].astype(str).unique())
    return [c for c in CONTROLLERS if c in present] + sorted(present - set(CONTROLLERS))


def controller_levels(df: pd.DataFrame) -> list[str]:
    """The study's two controllers, present or not, then every other one present: the
    columns of a table that compares them."""
    return [*CONTROLLERS, *(c for c in controllers_in(df) if c not in CONTROLLERS)]


def success_by_controller(df: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """n, successes and rate per controller."""
    out = {}
    for c in controllers_in(df):
        s = df.loc[df["controller"] == c, "success"].astype(bool)
        out[c] = {"n": int(s.size), "successes": int(s.sum()), "rate": float(s.mean())}
    return out


def fisher_controller(df: pd.DataFrame, rows=(SWITCHING, CONVEX)) -> dict[str, Any]:
    """Fisher's exact test of controller × success, for two controllers.

    Rows are `rows` (default (switching, convex)), columns (success, failure), so an odds
    ratio above 1 means the first controller has the higher odds of success.

    Returns:
        rows, columns, table, tested, odds_ratio, p, note. A table with an all-zero
        row or column (a controller missing, or every trial the same outcome) has no
        test: tested is False, p = 1.0 and the note says why.
    """
    table = []
    rows = list(rows)
    for c in rows:
        s = df.loc[df["controller"] == c, "success"].astype(bool)
        table.append([int(s.sum()), int((~s).sum())])
    t = np.array(table)
    res = {"rows": rows, "columns": ["success", "failure"], "table": table}
    if (t.sum(axis=0) == 0).any() or (t.sum(axis=1) == 0).any():
        empty = [f"row {r}" for r, v in zip(res["rows"], t.sum(axis=1), strict=True) if v == 0]
        empty += [
            f"column {k}" for k, v in zip(res["columns"], t.sum(axis=0), strict=True) if v == 0
        ]
        note = "degenerate table (" + ", ".join(empty) + " all zero): no test"
        return {**res, "tested": False, "odds_ratio": None, "p": 1.0, "note": note}
    odds, p = sps.fisher_exact(t, alternative="two-sided")
    note = None if np.isfinite(odds) and odds > 0 else "a zero cell: odds ratio is 0 or infinite"
    return {**res, "tested": True, "odds_ratio": _num(odds), "p": float(p), "note": note}


def fisher_pairwise(df: pd.DataFrame) -> list[dict[str, Any]]:
    """Fisher's exact test of each controller other than the study's two against each of
    them present: `fisher_controller` with rows (other, built-in).

    Returns:
        One dict per pair, with `controller` and `against` besides the test's fields, and
        `p_holm`: p adjusted by Holm's method over the pairs tested here (None where
        untested). [] when only the study's controllers ran.
    """
    present = controllers_in(df)
    pairs = [(c, b) for c in present if c not in CONTROLLERS for b in CONTROLLERS if b in present]
    out = [{"controller": c, "against": b, **fisher_controller(df, (c, b))} for c, b in pairs]
    tested = [r for r in out if r["tested"]]
    if tested:
        adjusted = multipletests([r["p"] for r in tested], method="holm")[1]
        for r, p in zip(tested, adjusted, strict=True):
            r["p_holm"] = float(p)
    for r in out:
        r.setdefault("p_holm", None)
    return out


def _design(df: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """Design frame and formula for the running-time ANOVA.

    Two-way controller × step size with interaction when orientation is no factor,
    else three-way controller × step size × orientation with all interactions. When
    there is more than one object (size, random_pose) it enters as an extra main
    effect: the study crossed the controller factors, not the objects, and a full
    object interaction would leave few trials per cell.

    Each factor is a pandas Categorical of its levels' names, sorted as patsy sorts
    strings: the same design matrix as from the strings themselves, but patsy reads a
    Categorical's codes where it would look at every string (three quarters of the
    time of building the study's designs).
    """
    d = pd.DataFrame(
        {
            "time_s": df["time_s"].astype(float).to_numpy(),
            "controller": _levels(df["controller"].astype(str)),
            "step_size": _levels(df["step_size_mm"].map("{:g}".format)),
            "orientation": _levels(df["orientation_deg"].map("{:g}".format)),
            "object": _levels(body_labels(df)),
        }
    )
    crossed = ["controller", "step_size"] + (["orientation"] if has_orientation(df) else [])
    # A one-level factor adds no column; leave it out so the formula names real terms.
    crossed = [f for f in crossed if d[f].nunique() > 1]
    if not crossed:
        raise ValueError("no factor with more than one level")
    rhs = " * ".join(f"C({f})" for f in crossed)
    if d["object"].nunique() > 1:
        rhs += " + C(object)"
    return d, f"time_s ~ {rhs}"


def _levels(names: pd.Series) -> pd.Categorical:
    """A factor's values as a Categorical whose categories are its names in sorted order
    (the order patsy gives the levels of strings, so the same columns in the same order),
    held as Python strings: patsy walks every value, and pandas' Arrow-backed strings are
    slow to walk one by one."""
    codes, uniques = pd.factorize(names, sort=True)
    return pd.Categorical.from_codes(codes, categories=pd.Index(list(uniques), dtype=object))


def anova_time(df: pd.DataFrame, successful_only: bool = False) -> dict[str, Any]:
    """ANOVA of running time by OLS and `anova_lm(typ=2)`.

    By default every trial enters, a failed one with the time at which it stopped (the
    timeout, mostly): the time a controller spends is a cost whether or not it
    succeeds. With `successful_only` it is the time to a grasp, which leaves out
    failures but may leave empty cells (then the design is reported singular).

    Args:
        df: the trials of one experiment.
        successful_only: use only the successful trials.

    Returns:
        formula, n, terms ({term: {df, sum_sq, F, p}}), residual ({df, sum_sq}) and
        error: None, or why there is no ANOVA (a singular or too small design) — the
        other fields are then absent or empty.
    """
    if successful_only:
        df = df[df["success"].astype(bool)]
    try:
        d, formula = _design(df)
    except ValueError as e:
        return {"formula": None, "n": int(len(df)), "terms": {}, "residual": None, "error": str(e)}
    res = {"formula": formula, "n": int(len(d)), "terms": {}, "residual": None, "error": None}
    try:
        with warnings.catch_warnings():
            # Zero residual variance gives divide warnings; the None F below says it.
            warnings.simplefilter("ignore")
            model = smf.ols(formula, data=d).fit()
            exog = model.model.exog
            if _rank(model.model.wexog_singular_values, exog.shape) < exog.shape[1]:
                raise ValueError("singular design: some factor cells are empty")
            if model.df_resid < 1:
                raise ValueError(f"too few trials: {len(d)} for {exog.shape[1]} parameters")
            table = anova_lm(model, typ=2)
    except (ValueError, np.linalg.LinAlgError) as e:
        return {**res, "error": str(e)}
    for term, row in table.iterrows():
        name = str(term).replace("C(", "").replace(")", "")
        if name == "Residual":
            res["residual"] = {"df": _num(row["df"]), "sum_sq": _num(row["sum_sq"])}
        else:
            res["terms"][name] = {
                "df": _num(row["df"]),
                "sum_sq": _num(row["sum_sq"]),
                "F": _num(row["F"]),
                "p": _num(row["PR(>F)"]),
            }
    return res


def _rank(singular_values: np.ndarray, shape: tuple[int, int]) -> int:
    """`np.linalg.matrix_rank` of a matrix of `shape` from its singular values (the OLS
    fit's, by `pinv`): the same tolerance, without a second SVD of the design."""
    tol = singular_values.max(initial=0.0) * max(shape) * np.finfo(singular_values.dtype).eps
    return int((singular_values > tol).sum())


def chi2_steps(df: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Pearson chi-squared test of success across step sizes, per controller.

    The table is step size × {success, failure}. No Yates correction: it only applies
    to 2×2 tables, and the plain Pearson statistic is what the study reports.

    Returns:
        {controller: {statistic, p, dof, table, step_sizes, min_expected, note}}; a
        table with a column all zero (every trial succeeded, or every one failed) or
        a single step size is skipped with a note.
    """
    out = {}
    for c in controllers_in(df):
        sub = df[df["controller"] == c]
        s = sub["success"].astype(bool)
        tab = pd.crosstab(sub["step_size_mm"], s).reindex(columns=[True, False], fill_value=0)
        res = {
            "step_sizes": [float(v) for v in tab.index],
            "table": tab.to_numpy().tolist(),
            "statistic": None,
            "p": None,
            "dof": None,
            "min_expected": None,
            "note": None,
        }
        if len(tab) < 2:
            res["note"] = "a single step size: no test"
        elif (tab.sum(axis=0) == 0).any():
            which = "success" if tab[True].sum() == 0 else "failure"
            res["note"] = f"no trial with {which}: no test"
        else:
            r = sps.chi2_contingency(tab.to_numpy(), correction=False)
            res.update(
                statistic=float(r.statistic),
                p=float(r.pvalue),
                dof=int(r.dof),
                min_expected=float(r.expected_freq.min()),
            )
            if r.expected_freq.min() < 5:
                res["note"] = "some expected counts below 5: p is approximate"
        out[c] = res
    return out


def failure_breakdown(df: pd.DataFrame) -> dict[str, Any]:
    """Outcomes of the failed trials, overall and per controller.

    Returns:
        n_failures, by_outcome (counts), equilibrium_share (share of failures that are
        `timeout_equilibrium`; None without failures), unreachable (trials whose
        outcome is `unreachable`), by_controller (the same, per controller).
    """

    def one(d: pd.DataFrame) -> dict[str, Any]:
        fail = d.loc[~d["success"].astype(bool), "outcome"].astype(str)
        counts = {str(k): int(v) for k, v in fail.value_counts().sort_index().items()}
        n = int(fail.size)
        return {
            "n_failures": n,
            "by_outcome": counts,
            "equilibrium_share": counts.get(EQUILIBRIUM, 0) / n if n else None,
            "unreachable": int((d["outcome"].astype(str) == UNREACHABLE).sum()),
        }

    res = one(df)
    res["by_controller"] = {c: one(df[df["controller"] == c]) for c in controllers_in(df)}
    return res


PAIR_KEYS = ["object", "scale", "step_size_mm", "orientation_deg", "trial"]
"""What makes two trials of one experiment a pair: the same pose (the sweep draws the
pose from these and not from the controller)."""


def paired_outcomes(df: pd.DataFrame) -> dict[str, Any]:
    """The two controllers on the same poses: how often they ran alike, and who won.

    Each convex-only trial is paired with the switching trial of the same pose. `alike`
    counts pairs with the same outcome and probe count (on a surface never believed
    concave the two controllers are one); `switching_only` and `convex_only` count pairs
    where just that controller succeeded. McNemar's exact test (statsmodels) asks
    whether those two differ: a paired test, more powerful here than Fisher's.

    Returns:
        pairs, alike, switching_only, convex_only, p (None without discordant pairs or
        without both controllers).
    """
    if not set(CONTROLLERS) <= set(df["controller"].astype(str).unique()):
        return {"pairs": 0, "alike": 0, "switching_only": 0, "convex_only": 0, "p": None}
    by = {c: df[df["controller"] == c] for c in CONTROLLERS}
    keys = [k for k in PAIR_KEYS if k in df.columns]
    pairs = by[CONVEX].merge(by[SWITCHING], on=keys, suffixes=("_c", "_s"))
    ok_c, ok_s = pairs["success_c"].astype(bool), pairs["success_s"].astype(bool)
    alike = (pairs["outcome_c"] == pairs["outcome_s"]) & (
        pairs["n_probes_c"] == pairs["n_probes_s"]
    )
    s_only, c_only = int((ok_s & ~ok_c).sum()), int((ok_c & ~ok_s).sum())
    p = None
    if s_only + c_only:
        table = [[int((ok_c & ok_s).sum()), c_only], [s_only, int((~ok_c & ~ok_s).sum())]]
        p = float(mcnemar(table, exact=True).pvalue)
    return {
        "pairs": int(len(pairs)),
        "alike": int(alike.sum()),
        "switching_only": s_only,
        "convex_only": c_only,
        "p": p,
    }


def experiment_stats(df: pd.DataFrame) -> dict[str, Any]:
    """All the statistics of one experiment.

    Args:
        df: the trials of one experiment.

    Returns:
        A JSON-serialisable dict: experiment, n_trials, objects, step_sizes,
        orientations, success (per controller), time_mean (per controller, s), fisher
        (switching vs convex), fisher_pairwise (each other controller vs each of them),
        paired, anova (all trials), anova_successful (successful trials), chi2_step,
        failures.
    """
    exps = sorted(df["experiment"].astype(str).unique())
    return _clean(
        {
            "experiment": exps[0] if len(exps) == 1 else exps,
            "n_trials": int(len(df)),
            "objects": sorted(body_labels(df).unique()),
            "step_sizes": sorted(float(v) for v in df["step_size_mm"].unique()),
            "orientations": sorted(float(v) for v in df["orientation_deg"].dropna().unique()),
            "success": success_by_controller(df),
            "time_mean": {
                c: float(df.loc[df["controller"] == c, "time_s"].mean()) for c in controllers_in(df)
            },
            "fisher": fisher_controller(df),
            "fisher_pairwise": fisher_pairwise(df),
            "paired": paired_outcomes(df),
            "anova": anova_time(df),
            "anova_successful": anova_time(df, successful_only=True),
            "chi2_step": chi2_steps(df),
            "failures": failure_breakdown(df),
        }
    )


def by_experiment(df: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The trials of each experiment, keyed by experiment id, in `experiment_order`."""
    exp = df["experiment"].astype(str)
    return {e: df[exp == e] for e in experiment_order(exp)}


def all_stats(df: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """`experiment_stats` for each experiment, keyed by experiment id."""
    return {e: experiment_stats(g) for e, g in by_experiment(df).items()}


def _num(x: Any) -> float | None:
    """A float, or None for NaN/inf (JSON has neither)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(x: Any) -> Any:
    """Recursively turn numpy scalars into Python ones and NaN/inf into None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _num(x)
    return x
