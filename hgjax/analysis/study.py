"""The study's findings, each checked against a run's trials.

`FINDINGS` is the study's list of claims as data: which experiment (and which part of
it) a claim is about, the claim, the study's own figure, and the check that computes
ours. `study_rows(df)` runs the checks of the experiments present and returns plain
rows for `study.json` and the report's "Against the study" section.

A finding *holds* when hgjax finds the same direction and the same significance verdict
at α = `ALPHA` as the study. Where the data to check it are missing (a controller not
run, no trials at the orientations the claim is about) the row says "not run" and holds
is None.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from scipy import stats as sps

from hgjax.analysis.stats import (
    ALPHA,
    _clean,
    anova_time,
    chi2_steps,
    failure_breakdown,
    fisher_controller,
)
from hgjax.names import CONTROLLERS, CONVEX, SWITCHING, controller_label

STUDY_EFFECTS = {"concave_cube": 0.566 - 0.0867}
"""The study's switching minus convex-only success per object, where it gives both rates."""
HIGH = 0.5
"""A success rate read as "high" where the study gives no figure."""


class Result(NamedTuple):
    """What hgjax finds for one claim."""

    ours: str  # our figure, as text
    test: str  # the test, as text ("–" for none)
    p: float | None  # the p-value that decides the verdict; None without a test
    holds: bool | None  # None: not run, or nothing to check (no failures)
    values: dict[str, Any] | None = None  # our numbers, for study.json


class Subset(NamedTuple):
    """The part of an experiment a claim is about; None keeps every level."""

    orientations: tuple[float, ...] | None = None  # nominal orientations, degrees
    scale: float | None = None  # size factor
    object: str | None = None  # object name

    def select(self, df: pd.DataFrame) -> pd.DataFrame:
        keep = np.ones(len(df), dtype=bool)
        if self.orientations is not None:
            o = df["orientation_deg"].to_numpy(dtype=float)
            keep &= np.isclose(o[:, None], np.array(self.orientations)).any(axis=1)
        if self.scale is not None:
            keep &= np.isclose(df["scale"].to_numpy(dtype=float), self.scale)
        if self.object is not None:
            keep &= (df["object"].astype(str) == self.object).to_numpy()
        return df[keep]

    def describe(self) -> str:
        """'at 60–90°', 'at ×1.5', 'of capped_cylinder', or '' for the whole experiment."""
        parts = []
        if self.object is not None:
            parts.append(f"of {self.object}")
        if self.scale is not None:
            parts.append(f"at ×{self.scale:g}")
        if self.orientations is not None:
            parts.append(f"at {min(self.orientations):g}–{max(self.orientations):g}°")
        return " ".join(parts)


class Finding(NamedTuple):
    """One claim of the study and how to check it."""

    id: str
    experiment: str  # the row is left out unless this experiment ran
    claim: str
    study: str  # the study's figure, as text
    check: Callable[[pd.DataFrame], Result]  # trials of `subset` -> ours
    subset: Subset = Subset()
    also: tuple[str, ...] = ()  # other experiments whose trials the check may use


def not_run(why: str) -> Result:
    return Result(f"not run ({why})", "–", None, None)


def _rate(s: pd.Series) -> str:
    return f"{100 * s.mean():.0f}% ({int(s.sum())}/{s.size})"


def _missing_controller(d: pd.DataFrame) -> str | None:
    """Why the two controllers cannot be compared on `d`, or None when they can."""
    if d.empty:
        return "no trials"
    absent = [controller_label(c) for c in CONTROLLERS if not (d["controller"] == c).any()]
    return f"no {' or '.join(absent)} trials" if absent else None


# Verdicts of a Fisher comparison: (convex-only rate, switching rate, p) -> holds.
def alike(c: float, s: float, p: float) -> bool:
    return p >= ALPHA


def switching_ahead(c: float, s: float, p: float) -> bool:
    return s > c and p < ALPHA


def both_high(c: float, s: float, p: float) -> bool:
    return p >= ALPHA and min(c, s) >= HIGH


def compare_success(d: pd.DataFrame, verdict: Callable[[float, float, float], bool]) -> Result:
    """Success rate per controller, Fisher's exact test, and the verdict on them."""
    if why := _missing_controller(d):
        return not_run(why)
    ok = {c: d.loc[d["controller"] == c, "success"].astype(bool) for c in CONTROLLERS}
    fis = fisher_controller(d)
    rates = {c: float(s.mean()) for c, s in ok.items()}
    return Result(
        ours=", ".join(f"{controller_label(c)} {_rate(s)}" for c, s in ok.items()),
        test="Fisher" if fis["tested"] else "Fisher (every trial alike: no test)",
        p=fis["p"],
        holds=verdict(rates[CONVEX], rates[SWITCHING], fis["p"]),
        values={f"rate_{c}": rates[c] for c in CONTROLLERS},
    )


def switching_faster(d: pd.DataFrame) -> Result:
    """Mean running time per controller and the controller term of the time ANOVA."""
    if why := _missing_controller(d):
        return not_run(why)
    means = {c: float(d.loc[d["controller"] == c, "time_s"].mean()) for c in CONTROLLERS}
    ours = ", ".join(f"{controller_label(c)} {m:.1f} s" for c, m in means.items())
    values = {f"time_mean_{c}": means[c] for c in CONTROLLERS}
    an = anova_time(d)
    term = an["terms"].get("controller")
    if an["error"] or term is None or term["p"] is None:
        why = an["error"] or "no controller term"
        return Result(ours, f"ANOVA not computed ({why})", None, None, values)
    return Result(
        ours=ours,
        test=f"ANOVA, controller F = {term['F']:.3g}",
        p=term["p"],
        holds=means[SWITCHING] < means[CONVEX] and term["p"] < ALPHA,
        values={**values, "F": term["F"]},
    )


def step_size_matters(d: pd.DataFrame) -> Result:
    """χ² of success across step sizes for each controller; holds when both differ.

    The p shown is the larger of the two, the one that decides. A controller whose
    trials all had the same outcome has no test and no difference across step sizes.
    """
    if why := _missing_controller(d):
        return not_run(why)
    chi = chi2_steps(d)
    if any(chi[c]["note"] == "a single step size: no test" for c in CONTROLLERS):
        return not_run("a single step size")
    parts, values = [], {}
    for c in CONTROLLERS:
        r = chi[c]
        values[f"chi2_{c}"], values[f"p_{c}"] = r["statistic"], r["p"]
        if r["p"] is None:
            parts.append(f"{controller_label(c)} no test ({r['note']})")
        else:
            sig = "p < 0.05" if r["p"] < ALPHA else "p ≥ 0.05"
            parts.append(
                f"{controller_label(c)} χ² = {r['statistic']:.3g}, df = {r['dof']} ({sig})"
            )
    ps = [chi[c]["p"] for c in CONTROLLERS]
    p = None if None in ps else max(ps)
    return Result(
        ours="; ".join(parts),
        test="χ² per controller (larger p)",
        p=p,
        holds=p is not None and p < ALPHA,
        values=values,
    )


def convex_better_small(d: pd.DataFrame) -> Result:
    """Convex-only success at ×0.5 against the other sizes pooled, Fisher 2×2."""
    d = d[(d["controller"] == CONVEX) & (d["object"].astype(str) == "concave_cube")]
    small = np.isclose(d["scale"].to_numpy(dtype=float), 0.5)
    if not small.any() or small.all():
        return not_run("no convex-only trials at ×0.5" if not small.any() else "only ×0.5")
    ok = d["success"].astype(bool)
    parts = [f"×{s:g} {_rate(g['success'].astype(bool))}" for s, g in d.groupby("scale")]
    table = [[int(ok[small].sum()), int((~ok[small]).sum())]]
    table.append([int(ok[~small].sum()), int((~ok[~small]).sum())])
    p = float(sps.fisher_exact(table, alternative="two-sided").pvalue)
    r_small, r_other = float(ok[small].mean()), float(ok[~small].mean())
    others = ", ".join(f"×{s:g}" for s in sorted(set(d["scale"][~small])))
    return Result(
        ours=f"{controller_label(CONVEX)} " + ", ".join(parts),
        test=f"Fisher, ×0.5 vs {others} pooled",
        p=p,
        holds=r_small > r_other and p < ALPHA,
        values={"rate_small": r_small, "rate_other": r_other, "table": table},
    )


def equilibria_share(d: pd.DataFrame, share: float = 0.7) -> Result:
    """Share of failures (both controllers) that are equilibria above threshold."""
    if d.empty:
        return not_run("no trials")
    fail = failure_breakdown(d)
    if not fail["n_failures"]:
        return Result("no failures", "–", None, None)
    each = [
        f"{controller_label(c)} {100 * v['equilibrium_share']:.0f}% of {v['n_failures']}"
        for c, v in fail["by_controller"].items()
        if v["n_failures"]
    ]
    eq = fail["equilibrium_share"]
    return Result(
        ours=f"{100 * eq:.0f}% of {fail['n_failures']} failures ({', '.join(each)})",
        test="–",
        p=None,
        holds=eq > share,
        values={
            "equilibrium_share": eq,
            **{
                f"equilibrium_share_{c}": v["equilibrium_share"]
                for c, v in fail["by_controller"].items()
            },
        },
    )


ALIKE = partial(compare_success, verdict=alike)
AHEAD = partial(compare_success, verdict=switching_ahead)
LOW_ANGLES = Subset(orientations=(0.0, 15.0, 30.0))
HIGH_ANGLES = Subset(orientations=(60.0, 75.0, 90.0))

FINDINGS: tuple[Finding, ...] = (
    Finding("sphere_alike", "sphere", "both controllers alike", "80% both", ALIKE),
    Finding("cube_alike", "cube", "both controllers alike", "not significant (p > 0.09)", ALIKE),
    Finding("cylinder_ahead", "cylinder", "switching ahead", "switching ahead, p < 1e-4", AHEAD),
    Finding(
        "cylinder_faster",
        "cylinder",
        "switching faster",
        "mean running time 158.7 s convex-only vs 61.6 s switching",
        switching_faster,
    ),
    Finding(
        "cylinder_low_angles",
        "cylinder",
        "convex-only far worse at 0–30°",
        "switching ahead (direction only)",
        AHEAD,
        LOW_ANGLES,
    ),
    Finding(
        "cylinder_high_angles",
        "cylinder",
        "both high at 60–90° (high read as ≥ 50% each and no significant difference)",
        "both high (direction only)",
        partial(compare_success, verdict=both_high),
        HIGH_ANGLES,
    ),
    Finding(
        "concave_cube_ahead",
        "concave_cube",
        "switching far ahead",
        "56.6% switching vs 8.67% convex-only, p < 1e-5",
        AHEAD,
    ),
    Finding(
        "concave_cube_step_size",
        "concave_cube",
        "step size matters for each controller",
        "χ² significant for each",
        step_size_matters,
    ),
    Finding(
        "size_1.5_ahead",
        "size",
        "switching ahead at ×1.5",
        "switching ahead, p < 1e-4",
        AHEAD,
        Subset(scale=1.5),
    ),
    Finding(
        "size_0.5_ahead",
        "size",
        "switching ahead at ×0.5",
        "switching ahead, p < 1e-4",
        AHEAD,
        Subset(scale=0.5),
    ),
    Finding(
        "size_convex_small",
        "size",
        "convex-only markedly better at ×0.5 than at the other sizes",
        "higher at ×0.5 (direction only)",
        convex_better_small,
        also=("concave_cube",),
    ),
    Finding(
        "random_pose_cylinder_ahead",
        "random_pose",
        "switching ahead on the capped cylinder",
        "switching 86%",
        AHEAD,
        Subset(object="capped_cylinder"),
    ),
    Finding(
        "random_pose_concave_cube_ahead",
        "random_pose",
        "switching ahead on the concave cube",
        "switching ahead (direction only)",
        AHEAD,
        Subset(object="concave_cube"),
    ),
    Finding(
        "random_pose_concave_cube_equilibria",
        "random_pose",
        "over 70% of the concave cube's failures are equilibria above threshold "
        "(e.g. both fingers on one corner)",
        "over 70%",
        equilibria_share,
        Subset(object="concave_cube"),
    ),
)


def check(f: Finding, df: pd.DataFrame) -> Result:
    """Ours for one finding, from all of a run's trials: the study's two controllers'
    (another one in the run, a user's own, is no part of the study's claims)."""
    exp = df["experiment"].astype(str)
    ours = exp.isin((f.experiment, *f.also)) & df["controller"].astype(str).isin(CONTROLLERS)
    d = f.subset.select(df[ours])
    if d.empty:
        return not_run(f"no trials {f.subset.describe()}".rstrip())
    return f.check(d)


def study_rows(df: pd.DataFrame, findings: tuple[Finding, ...] = FINDINGS) -> list[dict]:
    """One JSON-clean row per finding whose experiment ran, in the study's order.

    Args:
        df: trials, one row per trial (the columns of SPEC §5).
        findings: the claims to check.

    Returns:
        Dicts with keys id, experiment, claim, study, hgjax (our figure, text), test,
        p (float or None), holds (True, False, or None where not run) and values (our
        numbers); [] when no experiment of the study ran.
    """
    present = set(df["experiment"].astype(str).unique())
    rows = []
    for f in findings:
        if f.experiment not in present:
            continue
        r = check(f, df)
        row = {"id": f.id, "experiment": f.experiment, "claim": f.claim, "study": f.study}
        row |= {
            "hgjax": r.ours,
            "test": r.test,
            "p": r.p,
            "holds": r.holds,
            "values": r.values or {},
        }
        rows.append(_clean(row))
    return rows


def verdict_counts(rows: list[dict]) -> tuple[int, int]:
    """(findings that hold, findings checked); a row whose holds is None is not checked."""
    checked = [r for r in rows if r["holds"] is not None]
    return sum(bool(r["holds"]) for r in checked), len(checked)
