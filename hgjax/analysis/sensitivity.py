"""How much a finding depends on a choice the study left open: one parameter at a time.

A sensitivity sweep has one experiment with id `baseline` and others that each differ
from it in one thing only: a `[controller]` number (several numbers set to one value,
like `a1 = a2`, count as one), the sensing noise, or one dimension of its object
(`concave_cube(rim_mm=25)`). Every other factor — objects, scales, controllers, step
sizes, orientations, trials, pose — is the baseline's. For each experiment the effect is
the switching controller's success rate minus the convex-only one's, with its 95%
interval (Newcombe's hybrid score interval for a difference of two proportions,
statsmodels), drawn one panel per parameter with the baseline in every panel.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from statsmodels.stats.proportion import confint_proportions_2indep

from hgjax.errors import UserError
from hgjax.names import CONVEX, SWITCHING

if TYPE_CHECKING:  # the sweep's layer imports JAX: the report of any other run needs none
    from hgjax.host.sweep import Experiment, Sweep

BASELINE = "baseline"
LEVEL = 0.95
LABELS = {
    "tau_f": "τ_f, done threshold on |f_n|",
    "tau_m": "τ_m, done threshold on |m_n| (m)",
    "a1 = a2": "a1 = a2, curvature thresholds (m)",
    "recovery_attempts": "recovery attempts",
    "noise_deg": "sensing noise (°)",
}
_SAME = ("objects", "scales", "controllers", "step_sizes_mm", "orientations_deg",
         "perturb_deg", "trials", "pose", "position_sd_mm")  # fmt: skip


class Variation(NamedTuple):
    """What one experiment of a sensitivity sweep changes."""

    experiment: str
    parameter: str  # e.g. "tau_f", "a1 = a2", "noise_deg", "concave_cube rim_mm"
    value: float  # its value there (the baseline's for the baseline)
    baseline: float  # its value in the baseline


def is_sensitivity_sweep(sweep: Sweep) -> bool:
    return any(e.id == BASELINE for e in sweep.experiments) and len(sweep.experiments) > 1


def _settings(exp: Experiment) -> dict[str, float]:
    """Everything a sensitivity experiment may change, by name."""
    from hgjax.host.sweep import SENSING_FIELDS  # loaded with the sweep already
    from hgjax.trial.params import FIELDS

    params = exp.params()
    out = {f: float(getattr(params, f)) for f in FIELDS if f not in SENSING_FIELDS}
    out["noise_deg"] = math.degrees(params.noise_rad)
    out["force_noise_n"] = params.force_noise
    out["torque_noise_nmm"] = params.torque_noise * 1000.0
    out["hold_squeeze_n"] = params.hold_squeeze
    return out


def _object_dims(exp: Experiment, where: str) -> tuple[str, dict[str, float]]:
    from scenes.objects import builder_parameters, parse_builtin  # loaded with the sweep

    if len(exp.objects) != 1 or (parsed := parse_builtin(exp.objects[0])) is None:
        raise UserError(f"{where}: a sensitivity experiment has one built-in object")
    name, dims = parsed
    return name, {**builder_parameters(name), **dims}


def variations(sweep: Sweep) -> list[Variation]:
    """The variation of each experiment against the baseline, baseline first.

    Raises:
        UserError: no baseline, or an experiment that differs in nothing, in more than
            one thing, or in a factor a sensitivity sweep keeps fixed.
    """
    exps = {e.id: e for e in sweep.experiments}
    if BASELINE not in exps:
        raise UserError(f"sensitivity: the sweep has no experiment with id {BASELINE!r}")
    base = exps[BASELINE]
    base_settings = _settings(base)
    base_name, base_dims = _object_dims(base, f"sensitivity: experiment {BASELINE!r}")
    out = []
    for exp in sweep.experiments:
        if exp.id == BASELINE:
            continue
        where = f"sensitivity: experiment {exp.id!r}"
        name, dims = _object_dims(exp, where)
        fixed = [f for f in _SAME if f != "objects" and getattr(exp, f) != getattr(base, f)]
        if name != base_name:
            fixed.insert(0, "objects")
        if fixed:
            raise UserError(f"{where}: differs from {BASELINE!r} in {', '.join(fixed)}")
        settings = _settings(exp)
        changed = {k: v for k, v in settings.items() if v != base_settings[k]}
        changed |= {f"{name} {k}": v for k, v in dims.items() if v != base_dims[k]}
        if not changed or len(set(changed.values())) != 1:
            what = ", ".join(changed) or "nothing"
            raise UserError(f"{where}: changes {what}; it must change one thing")
        parameter, value = " = ".join(changed), next(iter(changed.values()))
        first = next(iter(changed))
        old = base_settings.get(first, base_dims.get(first.partition(" ")[2]))
        out.append(Variation(exp.id, parameter, value, old))
    baselines = {v.parameter: v.baseline for v in out}
    return [Variation(BASELINE, p, b, b) for p, b in baselines.items()] + out


def effects(trials: pd.DataFrame, variations: list[Variation]) -> pd.DataFrame:
    """Switching minus convex-only success per variation, with its 95% interval.

    Returns one row per variation (the baseline once per parameter): parameter, value,
    baseline (bool), experiment, n and successes per controller, diff, lo, hi.
    """
    rows = []
    for v in variations:
        g = trials[trials["experiment"] == v.experiment]
        counts = {}
        for c in (SWITCHING, CONVEX):
            s = g.loc[g["controller"] == c, "success"].astype(bool)
            counts[c] = (int(s.sum()), int(s.size))
        (s1, n1), (s2, n2) = counts[SWITCHING], counts[CONVEX]
        if n1 == 0 or n2 == 0:
            raise UserError(f"sensitivity: experiment {v.experiment!r} lacks a controller")
        lo, hi = confint_proportions_2indep(
            s1, n1, s2, n2, method="newcomb", compare="diff", alpha=1 - LEVEL
        )
        rows.append(
            {
                "parameter": v.parameter,
                "value": v.value,
                "baseline": v.experiment == BASELINE,
                "experiment": v.experiment,
                "n_switching": n1,
                "successes_switching": s1,
                "n_convex": n2,
                "successes_convex": s2,
                "diff": s1 / n1 - s2 / n2,
                "lo": float(lo),
                "hi": float(hi),
            }
        )
    return pd.DataFrame(rows).sort_values(["parameter", "value"], kind="stable", ignore_index=True)


def figure(table: pd.DataFrame, title: str, reference: float | None = None) -> Figure:
    """One panel per parameter: the effect and its interval against the value.

    reference: the study's own effect (a dashed line), if known.
    """
    params = list(dict.fromkeys(table["parameter"]))
    cols = min(4, len(params))
    rows = -(-len(params) // cols)
    fig = Figure(figsize=(3.2 * cols, 2.7 * rows + 0.6), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharey=True, squeeze=False)).ravel()
    for ax, p in zip(axes, params, strict=False):
        t = table[table["parameter"] == p]
        x = np.arange(len(t))
        ax.axhline(0.0, color="0.5", lw=0.8)
        if reference is not None:
            ax.axhline(100 * reference, color="#CC79A7", ls="--", lw=1.0, label="the study")
        colours = np.where(t["baseline"], "#0072B2", "#E69F00")
        err = np.vstack([t["diff"] - t["lo"], t["hi"] - t["diff"]]) * 100
        ax.errorbar(x, t["diff"] * 100, yerr=err, fmt="none", ecolor="0.3", capsize=3)
        ax.scatter(x, t["diff"] * 100, c=colours, zorder=3, s=28)
        ax.set_xticks(x, [f"{v:g}" for v in t["value"]])
        ax.set_xlabel(_label(p), fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(params) :]:
        ax.set_visible(False)
    for ax in axes[::cols]:
        ax.set_ylabel("switching − convex-only\nsuccess (points)", fontsize=8)
    if reference is not None:
        axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(
        f"Switching minus convex-only success on {title}, one choice changed at a time "
        f"(blue: hgjax's default; bars: {LEVEL:.0%} interval)",
        fontsize=10,
    )
    return fig


def _label(parameter: str) -> str:
    """Axis label: 'concave_cube rim_mm' -> 'concave_cube: rim (mm)'."""
    if parameter in LABELS:
        return LABELS[parameter]
    obj, _, dim = parameter.rpartition(" ")
    if dim.endswith("_mm"):
        return f"{obj}: {dim[:-3].replace('_', ' ')} (mm)".lstrip(": ")
    return parameter.replace("_", " ")
