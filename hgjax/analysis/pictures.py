"""Pictures of trials of a run: `hgjax show`, and the typical trials the report links.

`show` draws one trial (`show.trial_figure`, and on request `show.write_animation`).
`write_typical` picks, per experiment, a typical success and a typical failure (and, for
the study's experiments, a trial of each failure mode the study names), replays them
and writes their pictures into `RUN_DIR/trials/` with an index, `trials/pictures.json`,
that the report reads (`typical_pictures`) without simulating anything.

This module imports nothing heavy: the report imports it.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from hgjax.errors import UserError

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


def check_out(path: str | os.PathLike, flag: str, suffix: str) -> Path:
    """`path` as a Path, refused unless it ends in `suffix` and its folder exists."""
    path = Path(path)
    if path.suffix.lower() != suffix:
        raise UserError(f"{flag} {path}: the file name must end in {suffix}")
    if not path.parent.is_dir():
        raise UserError(f"{flag} {path}: folder {path.parent} does not exist")
    return path


def show(run_dir, trial: str, out, animate=None, render: bool = True):
    """Draw one trial of a run into `out` (PNG) and, if asked, `animate` (GIF).

    Args:
      run_dir: the run directory.
      trial: a trial id or a filter (`replay.select`).
      out, animate: the files to write.
      render: draw the hand with MuJoCo's renderer (else the figure goes without).

    Returns:
      (said, warned): lines for stdout (the trial, the files written) and for stderr
      (why the rendered view is missing; a replay that differs from the run).

    Raises:
      UserError: bad paths, no such run or trial.
    """
    out = check_out(out, "--out", ".png")
    animate = None if animate is None else check_out(animate, "--animate", ".gif")
    from hgjax.analysis import replay

    run = replay.load_run(run_dir)
    (r,) = replay.replay(run, [replay.select(run.trials, trial)])
    from hgjax.analysis import show as draw

    said, warned = [draw.describe(r)], []
    if (differs := replay.mismatch(r)) is not None:
        warned.append(f"show: the replay differs from the run: {differs}")
    note = draw_trial(r, out, render)
    if render and note:
        warned.append(f"show: no rendered view: {note}")
    said.append(f"wrote {out}")
    if animate is not None:
        from scenes.scene import build_scene

        scene = build_scene(r.row["object_spec"], float(r.row["scale"]))
        from hgjax.analysis.animation import write_animation

        said.append(f"wrote {_write(write_animation, r, scene.mesh, animate)}")
    return said, warned


def draw_trial(r, out: Path, render: bool = True) -> str | None:
    """The figure of one replayed trial, written to `out`; returns why it has no rendered
    view (None when it has one)."""
    from hgjax.analysis import show as draw
    from hgjax.analysis.figures import save
    from scenes.scene import build_scene

    scene = build_scene(r.row["object_spec"], float(r.row["scale"]))
    views, note = [], "not asked for (--no-render)"
    if render:
        from hgjax.analysis import render as gl

        q = gl.grasp_pose(scene, r.x)
        row = r.row
        quat = row[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy(float)
        pos = row[["pos_x", "pos_y", "pos_z"]].to_numpy(float)
        views, note = gl.render_grasp(scene, quat, pos, q, r.x[-1], r.n[-1])
    _write(save, draw.trial_figure(r, scene.mesh, views, note), out)
    return note


def _write(fn, *args):
    try:
        return fn(*args)
    except OSError as err:
        raise UserError(f"{args[-1]}: cannot write it ({err.strerror or err})") from None


def picks(trials) -> list[dict]:
    """The typical trials of each experiment (`replay.typical`): a success, a failure of
    the commonest failure outcome, and for the study's experiments a failure of each of
    `STUDY_MODES` that occurred; each as {experiment, kind, outcome, trial_id, file}."""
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


def write_typical(run_dir, workers=None, sweep=None) -> list[Path]:
    """Replay the run's typical trials (`picks`) and write their pictures and index into
    `RUN_DIR/trials/`; the figures are drawn in `workers` where given. `sweep`: the
    run's, as loaded (default: read from the run). Returns the pictures written."""
    from hgjax.analysis import replay
    from hgjax.files import atomic_write

    run = replay.load_run(run_dir, sweep)
    chosen = picks(run.trials)
    replays = replay.replay(run, [p["trial_id"] for p in chosen])
    folder = run.path / PICTURES
    folder.mkdir(exist_ok=True)
    jobs = [(r, run.path / p["file"]) for r, p in zip(replays, chosen, strict=True)]
    if workers is not None:
        futures = [workers.submit(draw_trial, *job) for job in jobs]
        notes = [f.result() for f in futures]
    else:
        notes = [draw_trial(*job) for job in jobs]
    for p, note in zip(chosen, notes, strict=True):
        p["rendered"] = note is None
    missing = {note for note in notes if note}
    if missing:
        print(f"pictures: no rendered view: {sorted(missing)[0]}", file=sys.stderr)
    text = json.dumps(chosen, indent=2) + "\n"
    atomic_write(folder / INDEX, lambda tmp: tmp.write_text(text))
    return [path for _, path in jobs]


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
