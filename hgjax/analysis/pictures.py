"""Which trials of a run are typical, and how the report shows their pictures.

`picks` chooses, per experiment, a typical success and a typical failure (and, for the
study's experiments, a trial of each failure mode the study names); `hgjax.seeing`
replays them and writes their pictures into `RUN_DIR/trials/` with an index,
`trials/pictures.json`, which the report reads (`typical_pictures`, `markdown`) without
simulating anything. This module imports nothing heavy: the report imports it.
"""

from __future__ import annotations

import json
from pathlib import Path

PICTURES = "trials"
INDEX = "pictures.json"
STUDY_MODES = ("timeout_equilibrium", "timeout_cycling")
"""The failure modes the study names: a search settled at an equilibrium above the done
thresholds, and one that oscillates (a fixed step too large for its equilibrium)."""
KINDS = {
    "success": "Typical success (the median probe count of the successes)",
    "failure": "Typical failure (the commonest failure outcome, at its median probe count)",
    "timeout_equilibrium": "A failure mode the study names: settled at an equilibrium "
    "above the done thresholds",
    "timeout_cycling": "A failure mode the study names: still cycling at the timeout",
}
"""How the report introduces each kind of picture of `picks`."""


def picks(trials) -> list[dict]:
    """The typical trials of each experiment (`replay.typical`): a success, a failure of
    the commonest failure outcome, and for the study's experiments a failure of each of
    `STUDY_MODES` that occurred; each as {experiment, kind, outcome, trial_id, file,
    caption}, a trial picked twice only once."""
    from hgjax.analysis.figures import figure_stem
    from hgjax.analysis.replay import typical
    from hgjax.analysis.stats import STUDY_ORDER, experiment_order

    out = []
    for exp in experiment_order(trials["experiment"]):
        g = trials[trials["experiment"] == exp]
        chosen = [("success", typical(g, True)), ("failure", typical(g, False))]
        if exp in STUDY_ORDER:
            chosen += [(mode, typical(g, False, mode)) for mode in STUDY_MODES]
        seen = set()
        for kind, tid in chosen:
            if tid is None or tid in seen:
                continue
            seen.add(tid)
            row = trials.loc[tid]
            out.append(
                {
                    "experiment": str(exp),
                    "kind": kind,
                    "outcome": str(row["outcome"]),
                    "trial_id": int(tid),
                    "file": f"{PICTURES}/{figure_stem(str(exp))}_{kind}.png",
                    "caption": _caption(row),
                }
            )
    return out


def _caption(row) -> str:
    """A trial's factors and end, for the report: 'convex-only, concave_cube, step 4 mm,
    45°: timeout_equilibrium after 123 probes'."""
    from hgjax.names import controller_label

    scale = f" ×{row['scale']:g}" if float(row["scale"]) != 1 else ""
    orient = float(row["orientation_deg"])
    pose = "" if orient != orient else f", {orient:g}°"  # NaN: no orientation factor
    return (
        f"{controller_label(row['controller'])}, {row['object']}{scale}, step "
        f"{float(row['step_size_mm']):g} mm{pose}: {row['outcome']} after "
        f"{int(row['n_probes'])} probes"
    )


def markdown(entries: list[dict]) -> list[str]:
    """The report's "Typical trials" lines for one experiment's `typical_pictures`."""
    if not entries:
        return []
    out = [
        "### Typical trials",
        "",
        "Each picture replays one trial (`hgjax show RUN_DIR --trial ID`): each fingertip's "
        "path of contacts coloured by its state, the final contacts and normals, the hand "
        "at the final grasp, and the residuals probe by probe.",
        "",
    ]
    for e in entries:
        kind = KINDS.get(e.get("kind"), str(e.get("kind")))
        out += [
            f"{kind}: trial {e.get('trial_id')}, {e.get('caption', e.get('outcome'))}.",
            "",
            f"![{e.get('experiment')}: {e.get('kind')}, trial {e.get('trial_id')}]({e['file']})",
            "",
        ]
    return out


def typical_pictures(run_dir, experiment: str) -> list[dict]:
    """The entries of `trials/pictures.json` for `experiment` whose picture exists (none
    when the run has no index, or an unreadable one)."""
    folder = Path(run_dir) / PICTURES
    try:
        entries = json.loads((folder / INDEX).read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(entries, list):
        return []
    return [
        e
        for e in entries
        if isinstance(e, dict)
        and e.get("experiment") == experiment
        and (Path(run_dir) / str(e.get("file"))).is_file()
    ]
