"""Statistics of a sweep, per experiment, as the study reported them.

Pure functions of a trials DataFrame (one row per trial, the columns of SPEC §5). Every
result is plain Python — ints, floats, str, lists, dicts, with NaN and ±inf turned into
None — so it goes straight into `stats.json`.
"""

from __future__ import annotations

import itertools
import math
import warnings
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from scipy import linalg
from scipy import stats as sps
from statsmodels.regression.linear_model import OLS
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
    # A label per distinct pair, not per row (15k rows are slow), the pairs told apart
    # by their two codes (faster than a MultiIndex of Arrow-backed strings).
    o_codes, objects = pd.factorize(df["object"].astype(str), use_na_sentinel=False)
    s_codes, scales = pd.factorize(df["scale"].astype(float), use_na_sentinel=False)
    pairs, codes = np.unique(o_codes * len(scales) + s_codes, return_inverse=True)
    labels = []
    for pair in pairs:
        o, s = str(objects[pair // len(scales)]), float(scales[pair % len(scales)])
        labels.append(o if math.isclose(s, 1.0) else f"{o} x{s:g}")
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


class Design(NamedTuple):
    """The running-time ANOVA's linear model, as patsy would build it from `formula`."""

    formula: str  # as patsy would read it, e.g. "time_s ~ C(controller) * C(step_size)"
    y: np.ndarray  # running times, (n,)
    exog: np.ndarray  # the design matrix, (n, p): intercept, then each term's columns
    terms: list[tuple[str, ...]]  # each term's factors, in the order of its columns
    columns: list[slice]  # each term's columns of `exog`


def _design(df: pd.DataFrame) -> Design:
    """Design matrix and formula for the running-time ANOVA.

    Two-way controller × step size with interaction when orientation is no factor,
    else three-way controller × step size × orientation with all interactions. When
    there is more than one object (size, random_pose) it enters as an extra main
    effect: the study crossed the controller factors, not the objects, and a full
    object interaction would leave few trials per cell.

    The matrix is the one patsy builds from the formula and the levels' names (tested
    bit for bit, column for column), built here from each factor's integer codes:
    patsy walked every string of every factor, most of the statistics' time. Its
    rules, for a formula whose every interaction has all its lower terms (full
    rank, treatment coding): the levels of a factor sorted as strings, the first one
    the reference; an intercept column, then the terms by degree, in the formula's
    order within a degree; an interaction's columns the products of its factors'
    columns, its first factor's levels varying fastest.
    """
    codes = {
        "controller": _factor(df["controller"], str),
        "step_size": _factor(df["step_size_mm"], "{:g}".format),
        "orientation": _factor(df["orientation_deg"], "{:g}".format),
        "object": _factor(body_labels(df), str),
    }
    crossed = ["controller", "step_size"] + (["orientation"] if has_orientation(df) else [])
    # A one-level factor adds no column; leave it out so the formula names real terms.
    crossed = [f for f in crossed if codes[f][1] > 1]
    if not crossed:
        raise ValueError("no factor with more than one level")
    rhs = " * ".join(f"C({f})" for f in crossed)
    extra = ["object"] if codes["object"][1] > 1 else []
    if extra:
        rhs += " + C(object)"
    terms = [(f,) for f in crossed + extra]
    terms += [t for k in range(2, len(crossed) + 1) for t in itertools.combinations(crossed, k)]
    # Each factor's treatment columns: an indicator of each level but the first.
    indicator = {}
    for f in crossed + extra:
        c, k = codes[f]
        indicator[f] = [c == level for level in range(1, k)]
    n = len(df)
    blocks, columns, start = [np.ones((n, 1))], [], 1
    for t in terms:
        # The last factor's levels slowest: product() varies its last item fastest.
        combos = itertools.product(*(indicator[f] for f in reversed(t)))
        block = np.array([np.logical_and.reduce(cols) for cols in combos], dtype=float).T
        blocks.append(block.reshape(n, -1))
        columns.append(slice(start, start + blocks[-1].shape[1]))
        start += blocks[-1].shape[1]
    exog = np.hstack(blocks)
    y = df["time_s"].astype(float).to_numpy()
    return Design(f"time_s ~ {rhs}", y, exog, terms, columns)


def _factor(values: pd.Series, name) -> tuple[np.ndarray, int]:
    """A factor's integer codes and number of levels, its levels the distinct
    `name(value)` strings in sorted order (as patsy orders the levels of strings).

    The values are told apart first and named after, one name per distinct value:
    formatting each of 15k floats was most of the design's time.
    """
    codes, uniques = pd.factorize(values, use_na_sentinel=False)
    names = [name(u) for u in uniques]
    rank = {n: i for i, n in enumerate(sorted(set(names)))}
    return np.array([rank[n] for n in names], dtype=np.intp)[codes], len(rank)


def anova_time(df: pd.DataFrame, successful_only: bool = False) -> dict[str, Any]:
    """ANOVA of running time: statsmodels' OLS fit and type II tests, as
    `anova_lm(typ=2)` computes them from the formula's model (`_type2`).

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
        design = _design(df)
    except ValueError as e:
        return {"formula": None, "n": int(len(df)), "terms": {}, "residual": None, "error": str(e)}
    res = {"formula": design.formula, "n": int(len(df)), "terms": {}, "residual": None}
    res["error"] = None
    exog = design.exog
    try:
        with warnings.catch_warnings():
            # Zero residual variance gives divide warnings; the None F below says it.
            warnings.simplefilter("ignore")
            model = OLS(design.y, exog).fit()
            if _rank(model.model.wexog_singular_values, exog.shape) < exog.shape[1]:
                raise ValueError("singular design: some factor cells are empty")
            if model.df_resid < 1:
                raise ValueError(f"too few trials: {len(df)} for {exog.shape[1]} parameters")
            table = _type2(model, design)
    except (ValueError, np.linalg.LinAlgError) as e:
        return {**res, "error": str(e)}
    for name, (sum_sq, dof, f, p) in table.items():
        res["terms"][name] = {"df": _num(dof), "sum_sq": _num(sum_sq), "F": _num(f), "p": _num(p)}
    res["residual"] = {"df": _num(model.df_resid), "sum_sq": _num(model.ssr)}
    return res


def _type2(model, design: Design) -> dict[str, tuple[float, float, float, float]]:
    """Type II tests of each term: {name: (sum_sq, df, F, p)}, the terms in the order of
    their columns.

    `statsmodels.stats.anova.anova2_lm_single`'s computation, step for step, on the
    design's own terms instead of patsy's: each term tested jointly with the higher
    terms that contain it, projected off those (a QR of L1 V L2'); the sum of squares
    backed out of F as F · df · SSR / residual df.
    """
    p = design.exog.shape[1]
    # Column-major, as the formula's model gives it (a DataFrame's array): the products
    # below take another BLAS path over a row-major matrix, which changes last digits.
    cov = np.asfortranarray(model.cov_params())
    eye = np.eye(p)
    out = {}
    for term, cols in zip(design.terms, design.columns, strict=True):
        higher = [
            c for t, c in zip(design.terms, design.columns, strict=True) if set(term) < set(t)
        ]
        l1 = list(range(cols.start, cols.stop))
        l2 = []
        for c in higher:
            l1 += range(c.start, c.stop)
            l2 += range(c.start, c.stop)
        L1, L2 = eye[l1], eye[l2]
        if L2.size:
            orth, _ = linalg.qr(np.dot(np.dot(L1, cov), L2.T))
            r = L1.shape[0] - L2.shape[0]
            L12 = np.dot(orth[:, -r:].T, L1)
        else:
            L12, r = L1, L1.shape[0]
        f = model.f_test(L12, cov_p=cov)
        fvalue, pvalue = float(np.squeeze(f.fvalue)), float(np.squeeze(f.pvalue))
        out[":".join(term)] = (fvalue * r * model.ssr / model.df_resid, float(r), fvalue, pvalue)
    return out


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
        s = sub["success"].astype(bool).to_numpy()
        step = sub["step_size_mm"].to_numpy(dtype=float)
        known = ~np.isnan(step)  # as pd.crosstab, which drops a missing step size
        steps, at = np.unique(step[known], return_inverse=True)
        ok, bad = (np.bincount(at[v[known]], minlength=len(steps)) for v in (s, ~s))
        tab = np.column_stack([ok, bad]).astype(np.int64)  # step size × (success, failure)
        res = {
            "step_sizes": [float(v) for v in steps],
            "table": tab.tolist(),
            "statistic": None,
            "p": None,
            "dof": None,
            "min_expected": None,
            "note": None,
        }
        if len(tab) < 2:
            res["note"] = "a single step size: no test"
        elif (tab.sum(axis=0) == 0).any():
            which = "success" if ok.sum() == 0 else "failure"
            res["note"] = f"no trial with {which}: no test"
        else:
            r = sps.chi2_contingency(tab, correction=False)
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
