"""The results report of a run directory: summary.csv, stats.json, study.json, figures,
report.md.

`write_report(run_dir)` reads `trials.parquet` and writes next to it. Every file is
written atomically (a temporary file, then `os.replace`), so a reader or a crashed run
never leaves half a report.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import pandas as pd
from threadpoolctl import threadpool_limits

from hgjax import profile
from hgjax.analysis import sensitivity
from hgjax.analysis.figures import draw_all, figure_jobs, figure_stem, save, shares
from hgjax.analysis.pictures import markdown, typical_pictures
from hgjax.analysis.stats import (
    ALPHA,
    EQUILIBRIUM,
    REQUIRED_COLUMNS,
    body_labels,
    by_experiment,
    controller_levels,
    controllers_in,
    experiment_order,
    experiment_stats,
    summary_table,
)
from hgjax.analysis.study import STUDY_EFFECTS, study_rows, verdict_counts
from hgjax.errors import UserError
from hgjax.files import atomic_write
from hgjax.host.workers import ONE_THREAD, Workers, computes_statistics
from hgjax.names import CONVEX, SWITCHING, controller_label

NUMERIC_COLUMNS = ("scale", "step_size_mm", "orientation_deg", "time_s", "n_probes")


def write_report(run_dir: str | os.PathLike, workers: Workers | None = None) -> Path:
    """Write the statistics, figures and markdown report of a run.

    With `workers` (`hgjax.host.workers.picture_workers`, which `hgjax run` starts before
    its trials for the typical trials' pictures, so they are up and warm by now), the
    figures are drawn in them, a share each (`figures.shares`), while this process
    computes the statistics; with at least `REPORT_CORES` workers (a GPU's host), the
    statistics are computed in them too (the study's findings, the summary and each
    experiment's, side by side). Without, one job after another
    here (`hgjax report`, and `hgjax run --no-pictures` on fewer cores than
    `REPORT_CORES`: workers started for the report alone cost more than they save on a
    small machine, PERFORMANCE.md v9 and v19). The files are the same, byte for byte,
    either way.

    Args:
        run_dir: a run directory holding `trials.parquet` (and optionally `run.json`
            with keys `wall_s`, `device`).
        workers: processes to draw the figures in, or None.

    Returns:
        The path of `report.md`, written last, once every file it links is.

    Raises:
        UserError: the directory or `trials.parquet` is missing, unreadable, empty, or
            lacks a required column.
    """
    run = Path(run_dir)
    with profile.part("report/load"):
        df = load_trials(run)
    experiments = by_experiment(df)
    jobs = figure_jobs(df, run)
    drawing, computing, whole = [], {}, {}
    if workers is not None and computes_statistics(workers.processes):
        # Cores to spare (a GPU's host): the study's findings, the summary and each
        # experiment's statistics in the workers too, the largest first, ahead of the
        # figures.
        with profile.part("report/statistics"):
            whole = {fn: workers.submit(fn, df) for fn in (study_rows, summary_table)}
            largest = sorted(experiments, key=lambda e: -len(experiments[e]))
            computing = {e: workers.submit(experiment_stats, experiments[e]) for e in largest}
    if workers is not None:
        with profile.part("report/figures"):
            drawing = [workers.submit(draw_all, share) for share in shares(jobs, workers.processes)]
    # One BLAS thread: threaded LAPACK changes the ANOVAs' last digits with the number
    # of cores, and one thread gives the same files on every machine (a worker has one).
    with profile.part("report/statistics"), threadpool_limits(ONE_THREAD):
        study = whole[study_rows].result() if whole else study_rows(df)
        summary = whole[summary_table].result() if whole else summary_table(df)
        stats = {
            e: computing[e].result() if computing else experiment_stats(g)
            for e, g in experiments.items()
        }
    if workers is None:
        with profile.part("report/figures"):
            draw_all(jobs)
    with profile.part("report/markdown"):
        _write_text(run / "summary.csv", summary.to_csv(index=False))
        _write_text(run / "stats.json", json.dumps(stats, indent=2, allow_nan=False) + "\n")
        if study:
            text = json.dumps(study, indent=2, allow_nan=False) + "\n"
            _write_text(run / "study.json", text)
        typical = {e: typical_pictures(run, e) for e in experiments}
        names = [job[3].name for job in jobs]
        md = render_report(df, stats, names, _run_info(run), study, typical)
        md += _sensitivity(run, df)
    with profile.part("report/figures"):  # in the workers: what is left of it
        for future in drawing:
            future.result()
    path = run / "report.md"
    _write_text(path, md)
    return path


def _sensitivity(run: Path, df: pd.DataFrame) -> str:
    """For a sensitivity sweep (`hgjax.analysis.sensitivity`): its table, figure and section."""
    if sensitivity.BASELINE not in set(df["experiment"]):
        return ""
    from hgjax.analysis.replay import read_sweep

    try:
        sweep = read_sweep(run, df)
    except UserError as e:
        print(f"report: no sensitivity section: {e}", file=sys.stderr)
        return ""
    if not sensitivity.is_sensitivity_sweep(sweep):
        return ""
    table = sensitivity.effects(df, sensitivity.variations(sweep))
    _write_text(run / "sensitivity.csv", table.to_csv(index=False))
    base = next(e for e in sweep.experiments if e.id == sensitivity.BASELINE)
    reference = STUDY_EFFECTS.get(base.objects[0])
    title = f"{', '.join(body_labels(df[df['experiment'] == base.id]).unique())}"
    save(sensitivity.figure(table, title, reference), run / "sensitivity.png")
    rows = [
        [
            r.parameter,
            f"{r.value:g}" + (" (default)" if r.baseline else ""),
            f"{r.successes_convex}/{r.n_convex}",
            f"{r.successes_switching}/{r.n_switching}",
            f"{100 * r.diff:+.0f} [{100 * r.lo:+.0f}, {100 * r.hi:+.0f}]",
        ]
        for r in table.itertuples()
    ]
    held = int((table["lo"] > 0).sum())
    lines = [
        "## Sensitivity",
        "",
        f"Each experiment changes one choice of the `{sensitivity.BASELINE}` experiment. The "
        f"effect is switching minus convex-only success, in points, with its "
        f"{sensitivity.LEVEL:.0%} interval (Newcombe). It stays above zero in {held} of "
        f"{len(table)} rows.",
        "",
    ]
    head = ["parameter", "value", controller_label(CONVEX), controller_label(SWITCHING), "effect"]
    lines += _table(head, rows)
    lines += ["![sensitivity](sensitivity.png)", ""]
    return "\n".join(lines)


def load_trials(run: Path) -> pd.DataFrame:
    """Read and check `trials.parquet`; every problem is one UserError line."""
    if not run.is_dir():
        raise UserError(f"{run}: no such run directory")
    path = run / "trials.parquet"
    if not path.is_file():
        raise UserError(f"{path}: missing (is {run} a run directory?)")
    try:
        df = pd.read_parquet(path)
    except Exception as e:  # pyarrow raises several types for a corrupt file
        raise UserError(f"{path}: cannot read as parquet ({type(e).__name__})") from e
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise UserError(f"{path}: missing column(s) {', '.join(missing)}")
    if df.empty:
        raise UserError(f"{path}: no trials")
    for c in NUMERIC_COLUMNS:
        try:
            df[c] = pd.to_numeric(df[c]).astype(float)
        except (TypeError, ValueError) as e:
            raise UserError(f"{path}: column {c} is not numeric") from e
    if df["success"].isna().any():
        raise UserError(f"{path}: column success has missing values")
    df["success"] = df["success"].astype(bool)
    for c in ("experiment", "object", "controller", "outcome"):
        df[c] = df[c].astype(str)
    return df


def render_report(
    df: pd.DataFrame,
    stats: dict[str, Any],
    figures: list[str],
    run_info: dict[str, Any] | None = None,
    study: list[dict[str, Any]] | None = None,
    typical: dict[str, list[dict[str, Any]]] | None = None,
) -> str:
    """The markdown text of the report.

    Args:
        df: trials, as checked by `load_trials`.
        stats: `all_stats(df)`.
        figures: file names of the figures, relative to the report.
        run_info: the contents of `run.json`, if any.
        study: `study.study_rows(df)` (default: computed here).
        typical: per experiment, its typical trials' pictures (`pictures.typical_pictures`).
    """
    lines = ["# Results", ""]
    lines += _overview(df, run_info)
    lines += _study_section(study_rows(df) if study is None else study)
    for exp in experiment_order(df["experiment"]):
        g = df[df["experiment"] == exp]
        stem = figure_stem(exp)
        names = {f"{stem}_{kind}.png" for kind in ("success", "success_map", "time")}
        figs = [f for f in figures if f in names]
        lines += _experiment_section(str(exp), g, stats[str(exp)], figs)
        lines += markdown((typical or {}).get(str(exp), []))
    return "\n".join(lines).rstrip() + "\n"


def _overview(df: pd.DataFrame, run_info: dict[str, Any] | None) -> list[str]:
    n = len(df)
    out = ["## Overview", ""]
    if run_info and "wall_s" in run_info:
        device = f" on {run_info['device']}" if run_info.get("device") else ""
        out += [f"Run: {n} trials, wall time {float(run_info['wall_s']):.1f} s{device}.", ""]
    exps = experiment_order(df["experiment"])
    out += [
        f"{n} trials in {len(exps)} experiment(s): {', '.join(exps)}; "
        f"{int(df['success'].sum())} succeeded ({_pct(df['success'].mean())}).",
        "",
    ]
    rows = []
    levels = controller_levels(df)
    for exp in exps:
        g = df[df["experiment"] == exp]
        rates = [f"{_pct(g.loc[g['controller'] == c, 'success'].mean())}" for c in levels]
        rows.append([exp, ", ".join(sorted(body_labels(g).unique())), str(len(g)), *rates])
    out += _table(
        [
            "experiment",
            "objects",
            "trials",
            *(f"{controller_label(c)} success" for c in levels),
        ],
        rows,
    )
    counts = pd.crosstab(df["outcome"], df["controller"])[controllers_in(df)]
    rows = [[o, *(str(int(v)) for v in r), str(int(r.sum()))] for o, r in counts.iterrows()]
    out += ["Outcomes of all trials:", ""]
    out += _table(["outcome", *[controller_label(c) for c in counts.columns], "total"], rows)
    return out


def _study_section(rows: list[dict[str, Any]]) -> list[str]:
    """The study's findings against ours; nothing when no experiment of the study ran."""
    if not rows:
        return []
    out = [
        "## Against the study",
        "",
        "A finding holds where hgjax finds the same direction and the same significance "
        f"verdict at α = {ALPHA:g} as the study (– where it could not be checked).",
        "",
    ]
    verdict = {True: "yes", False: "no", None: "–"}
    cells = [
        [f"`{r['experiment']}`: {r['claim']}", r["study"], r["hgjax"], r["test"], _p(r["p"])]
        + [verdict[r["holds"]]]
        for r in rows
    ]
    out += _table(["finding", "study", "hgjax", "test", "p", "holds"], cells)
    held, checked = verdict_counts(rows)
    unchecked = f"; {len(rows) - checked} could not be checked" if checked < len(rows) else ""
    return out + [f"{held} of {checked} findings checked hold{unchecked}.", ""]


def _experiment_section(
    exp: str, g: pd.DataFrame, st: dict[str, Any], figs: list[str]
) -> list[str]:
    out = [f"## Experiment `{exp}`", ""]
    out += [
        f"Objects: {', '.join(st['objects'])}. {st['n_trials']} trials; step sizes "
        f"{', '.join(f'{s:g}' for s in st['step_sizes'])} mm"
        + (
            f"; orientations {', '.join(f'{o:g}' for o in st['orientations'])}°."
            if len(st["orientations"]) > 1
            else "."
        ),
        "",
    ]
    out += ["### Findings", ""] + [f"- {s}" for s in findings(st)] + [""]
    out += ["### Success", ""]
    out += _table(
        ["controller", "trials", "successes", "success rate"],
        [
            [controller_label(c), str(v["n"]), str(v["successes"]), _pct(v["rate"])]
            for c, v in st["success"].items()
        ],
    )
    out += _step_table(g)
    if len(st["orientations"]) > 1:
        out += _orientation_tables(g)
    out += _held_table(g)
    out += ["### Tests", ""] + _tests(st)
    out += ["### Failures", ""] + _failures(st["failures"])
    if figs:
        out += ["### Figures", ""]
        out += [
            f"![{exp}: {f.removeprefix(figure_stem(exp) + '_')[:-4]}]({f})" + "\n" for f in figs
        ]
    return out


def _held_table(g: pd.DataFrame) -> list[str]:
    """Physics sensing's hold test (`held`, absent or NaN for geometric trials): of each
    controller's done grasps, how many held the released object against every push."""
    if "held" not in g or g["held"].isna().all():
        return []
    rows = []
    for c, h in g[g["success"]].groupby("controller", sort=False)["held"]:
        held = int(h.astype(bool).sum())
        rows.append([controller_label(c), str(len(h)), str(held), _pct(held / len(h))])
    note = (
        "Done grasps that held the released object against a push along each of ±x, ±y, ±z "
        "(physics sensing, `hgjax.trial.physics.hold`)."
    )
    lines = ["### Held", "", note, ""]
    return lines + _table(["controller", "done", "held", "held rate"], rows)


def findings(st: dict[str, Any]) -> list[str]:
    """Plain-language statements generated from one experiment's statistics."""
    out = []
    succ, fis = st["success"], st["fisher"]
    if CONVEX in succ and SWITCHING in succ:
        s, c = succ[SWITCHING], succ[CONVEX]
        head = (
            f"The switching controller succeeded in {_pct(s['rate'])} of trials "
            f"({s['successes']}/{s['n']}) vs {_pct(c['rate'])} for convex-only "
            f"({c['successes']}/{c['n']})"
        )
        if not fis["tested"]:
            out.append(f"{head}; no Fisher test ({fis['note']}).")
        elif fis["p"] < ALPHA:
            odds = f", odds ratio {fis['odds_ratio']:.3g}" if fis["odds_ratio"] else ""
            out.append(f"{head}: a significant difference (Fisher p = {_p(fis['p'])}{odds}).")
        else:
            out.append(f"{head}: no significant difference (Fisher p = {_p(fis['p'])}).")
    pairwise = st.get("fisher_pairwise", [])
    out += [_pair_finding(r, succ) for r in pairwise]
    if not (CONVEX in succ and SWITCHING in succ) and not pairwise:
        ran = ", ".join(controller_label(c) for c in succ)
        out.append(f"Only {ran} ran here: no comparison of controllers (no Fisher test).")
    for c, r in st["chi2_step"].items():
        name = controller_label(c)
        if r["p"] is None:
            out.append(f"For {name}, success across step sizes was not tested ({r['note']}).")
            continue
        test = f"χ² = {r['statistic']:.3g}, df = {r['dof']}, p = {_p(r['p'])}"
        rates = [ok / (ok + bad) for ok, bad in r["table"]]
        best, worst = (
            max(range(len(rates)), key=rates.__getitem__),
            min(range(len(rates)), key=rates.__getitem__),
        )
        span = (
            f"highest {_pct(rates[best])} at {r['step_sizes'][best]:g} mm, "
            f"lowest {_pct(rates[worst])} at {r['step_sizes'][worst]:g} mm"
        )
        if r["p"] < ALPHA:
            out.append(f"Success of {name} depended on step size ({test}), {span}.")
        else:
            out.append(
                f"Success of {name} showed no significant difference across step "
                f"sizes ({test}; {span})."
            )
    means = ", ".join(f"{v:.0f} s for {controller_label(c)}" for c, v in st["time_mean"].items())
    out.append(f"{_anova_finding(st['anova'], 'Running time')} Mean running time: {means}.")
    out.append(_anova_finding(st["anova_successful"], "Among successful trials, running time"))
    fail = st["failures"]
    if fail["n_failures"]:
        out.append(
            f"Of {fail['n_failures']} failures, {_pct(fail['equilibrium_share'])} were "
            f"equilibria above threshold ({EQUILIBRIUM}); {fail['unreachable']} "
            "trial(s) were unreachable."
        )
    else:
        out.append("No trial failed.")
    return out


def _pair_finding(r: dict[str, Any], succ: dict[str, Any]) -> str:
    """One sentence: a controller of one's own against a built-in (`fisher_pairwise`)."""
    a, b = succ[r["controller"]], succ[r["against"]]
    mine, theirs = controller_label(r["controller"]), controller_label(r["against"])
    head = (
        f"The {mine} controller succeeded in {_pct(a['rate'])} of trials "
        f"({a['successes']}/{a['n']}) vs {_pct(b['rate'])} for {theirs} "
        f"({b['successes']}/{b['n']})"
    )
    if not r["tested"]:
        return f"{head}; no Fisher test ({r['note']})."
    test = f"Fisher p = {_p(r['p'])}, Holm-adjusted {_p(r['p_holm'])}"
    if r["p_holm"] < ALPHA:
        return f"{head}: a significant difference ({test})."
    return f"{head}: no significant difference ({test})."


def _step_table(g: pd.DataFrame) -> list[str]:
    """Success per step size, one column per controller (× object)."""
    g = g.assign(body=body_labels(g))
    bodies = sorted(g["body"].unique())
    ctrls = controllers_in(g)
    cols = [(b, c) for b in bodies for c in ctrls]
    head = [controller_label(c) + (f" — {b}" if len(bodies) > 1 else "") for b, c in cols]
    # One grouping for every cell: selecting each cell's rows was most of the markdown's
    # time. A cell's rate is its successes over its trials, as the mean of its bools.
    counts = g.groupby(["step_size_mm", "body", "controller"], sort=True)["success"]
    counts = counts.agg(["sum", "size"])
    cell = {k: (int(ok), int(n)) for k, ok, n in counts.itertuples(name=None)}
    rows = []
    for step in counts.index.get_level_values(0).unique():
        cells = []
        for b, c in cols:
            ok, n = cell.get((step, b, c), (0, 0))
            cells.append(f"{_pct(ok / n)} ({ok}/{n})" if n else "–")
        rows.append([f"{step:g}", *cells])
    return ["Success per step size:", ""] + _table(["step size (mm)", *head], rows)


def _orientation_tables(g: pd.DataFrame) -> list[str]:
    """Success per orientation × step size, 'convex-only / switching' (/ any other
    controller) in each cell."""
    g = g.assign(body=body_labels(g))
    steps = sorted(g["step_size_mm"].unique())
    levels = controller_levels(g)
    out = []
    for body, bg in g.groupby("body", sort=True):
        rate = bg.groupby(["orientation_deg", "step_size_mm", "controller"])["success"].mean()
        rate = rate.to_dict()  # looked up per cell: a dict, not the MultiIndex
        rows = []
        for o in sorted(bg["orientation_deg"].dropna().unique()):
            cells = []
            for s in steps:
                vals = [rate.get((o, s, c)) for c in levels]
                cells.append(" / ".join("–" if v is None else f"{100 * v:.0f}" for v in vals))
            rows.append([f"{o:g}", *cells])
        out += [
            f"Success (%) of {body} per orientation (rows, °) and step size (columns, mm), "
            f"as {' / '.join(controller_label(c) for c in levels)}:",
            "",
        ]
        out += _table(["orientation (°)", *[f"{s:g}" for s in steps]], rows)
    return out


def _tests(st: dict[str, Any]) -> list[str]:
    fis, an = st["fisher"], st["anova"]
    (a, b), (c, d) = fis["table"]
    odds = "–" if fis["odds_ratio"] is None else f"{fis['odds_ratio']:.3g}"
    out = [
        f"Fisher's exact test, controller × success (switching {a}/{a + b}, convex-only "
        f"{c}/{c + d}): odds ratio {odds}, p = {_p(fis['p'])}"
        + (f" ({fis['note']})." if fis["note"] else "."),
        "",
    ]
    pairwise = st.get("fisher_pairwise", [])
    if pairwise:
        rows = [
            [
                controller_label(r["controller"]),
                controller_label(r["against"]),
                " vs ".join(f"{ok}/{ok + bad}" for ok, bad in r["table"]),
                "–" if r["odds_ratio"] is None else f"{r['odds_ratio']:.3g}",
                _p(r["p"]) if r["tested"] else "–",
                _p(r["p_holm"]),
            ]
            for r in pairwise
        ]
        out += [
            "Fisher's exact test of each other controller against each built-in "
            "(Holm's adjustment over these pairs):",
            "",
        ]
        out += _table(["controller", "against", "successes", "odds ratio", "p", "Holm p"], rows)
    pr = st["paired"]
    if pr["pairs"]:
        test = "" if pr["p"] is None else f"; McNemar's exact test p = {_p(pr['p'])}"
        out += [
            f"Paired on the same poses ({pr['pairs']} pairs): the controllers ran alike in "
            f"{pr['alike']}; only switching succeeded in {pr['switching_only']}, only "
            f"convex-only in {pr['convex_only']}{test}.",
            "",
        ]
    out += _anova_lines(
        an, "ANOVA of running time over all trials, a failed one at the time it stopped"
    )
    out += _anova_lines(st["anova_successful"], "ANOVA of running time, successful trials only")
    rows = [
        [
            controller_label(c),
            _f(r["statistic"]),
            "–" if r["dof"] is None else str(r["dof"]),
            _p(r["p"]),
            r["note"] or "",
        ]
        for c, r in st["chi2_step"].items()
    ]
    out += ["Chi-squared test of success across step sizes, per controller:", ""]
    out += _table(["controller", "χ²", "df", "p", "note"], rows)
    return out


def _anova_finding(an: dict[str, Any], subject: str) -> str:
    """One sentence: which ANOVA terms are significant, and which are not."""
    if an["error"]:
        return f"{subject}: no ANOVA ({an['error']})."
    terms = an["terms"]
    sig = [t for t, v in terms.items() if v["p"] is not None and v["p"] < ALPHA]
    if not sig:
        return f"{subject} showed no significant effect of any factor."
    parts = [f"{_term(t)} (F = {_f(terms[t]['F'])}, p = {_p(terms[t]['p'])})" for t in sig]
    ns = [_term(t) for t in terms if t not in sig]
    rest = f"; no significant effect of {', '.join(ns)}" if ns else ""
    return f"{subject} differed significantly with {'; '.join(parts)}{rest}."


def _anova_lines(an: dict[str, Any], title: str) -> list[str]:
    if an["error"]:
        return [f"{title}: not computed ({an['error']}).", ""]
    head = (
        f"{title} (type II, `{an['formula']}`, n = {an['n']}, "
        f"residual df = {an['residual']['df']:g}):"
    )
    rows = [[t, f"{v['df']:g}", _f(v["F"]), _p(v["p"])] for t, v in an["terms"].items()]
    return [head, ""] + _table(["term", "df", "F", "p"], rows)


def _failures(fail: dict[str, Any]) -> list[str]:
    by_c = fail["by_controller"]
    outcomes = sorted(fail["by_outcome"])
    if not outcomes:
        return ["No failures.", ""]
    rows = [
        [o, *(str(v["by_outcome"].get(o, 0)) for v in by_c.values()), str(fail["by_outcome"][o])]
        for o in outcomes
    ]
    rows.append(
        [
            f"share {EQUILIBRIUM}",
            *(_pct(v["equilibrium_share"]) for v in by_c.values()),
            _pct(fail["equilibrium_share"]),
        ]
    )
    out = _table(["failure outcome", *(controller_label(c) for c in by_c), "total"], rows)
    return out + [f"Unreachable trials: {fail['unreachable']}.", ""]


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return out + [""]


def _pct(x: float | None) -> str:
    return "–" if x is None or pd.isna(x) else f"{100 * x:.0f}%"


def _p(p: float | None) -> str:
    """p-values: three significant digits, scientific (1.2e-9) below 0.001."""
    if p is None:
        return "–"
    if p >= 0.001:
        return f"{p:.3g}"
    mantissa, exponent = f"{p:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _term(term: str) -> str:
    """ANOVA term in words: 'controller:step_size' -> 'controller × step size'."""
    return term.replace("_", " ").replace(":", " × ")


def _f(x: float | None) -> str:
    return "–" if x is None else f"{x:.3g}"


def _run_info(run: Path) -> dict[str, Any] | None:
    """`run.json`, if present and readable; it is optional, so a bad one is skipped."""
    try:
        info = json.loads((run / "run.json").read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))
