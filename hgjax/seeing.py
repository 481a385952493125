"""Seeing a trial: `hgjax show`, and the pictures of a run's typical trials that
`hgjax run` draws for the report.

The layer that runs what the analysis only reads: `replay` gives trials' per-probe
records, the run's own where it kept them, else the trials simulated again from their
inputs (JAX: `rollout.trace` for one trial, jitted, on the run's model: every object of
the run in the run's order and its controllers; the program `runner.write_records`
compiles, so the compilation cache serves both); `render` draws the hand (MuJoCo); the
figures are `hgjax.analysis.show`'s and `animation`'s; which trials are typical, the
index of their pictures and the report's lines about them, `analysis.pictures`.
"""

from __future__ import annotations

import json
import os
import sys
import threading
from pathlib import Path

from hgjax import profile
from hgjax import render as gl
from hgjax.analysis import pictures
from hgjax.analysis import replay as records
from hgjax.analysis import show as draw
from hgjax.analysis.animation import write_animation
from hgjax.analysis.figures import save
from hgjax.analysis.replay import Replay, Run
from hgjax.errors import UserError
from hgjax.files import atomic_write
from hgjax.names import Outcome
from scenes.scene import build_scene


def replay(run: Run, ids: list[int]) -> list[Replay]:
    """Each trial's per-probe record, in the order of `ids`: the run's where it kept one,
    else simulated again (one compile per record length, `rollout.max_probes`)."""
    params = records.experiment_params(run)
    out: dict[int, Replay] = {}
    kept = set() if run.records is None else set(run.records["trial_id"])
    for tid in ids:
        if tid in kept:
            rows = run.records[run.records["trial_id"] == tid]
            row = run.trials.loc[tid]
            out[tid] = records.from_rows(row, rows, None, True, params[row["experiment"]])
    todo = [tid for tid in dict.fromkeys(ids) if tid not in out]
    if todo:
        out |= _simulate(run, todo, params)
    return [out[tid] for tid in ids]


def _simulate(run: Run, ids: list[int], params) -> dict[int, Replay]:
    """The trials `ids` simulated again, each with its record (`rollout.trace`)."""
    from hgjax.host import columns
    from hgjax.trial import rollout

    trials = run.trials
    model, keys, names = _model(run.sweep, trials)
    out = {}
    for tid in ids:
        row = trials.loc[tid]
        p = params[row["experiment"]]
        one = columns.one_trial(trials.loc[[tid]], keys, names)
        res, rec = rollout.traced(model, p, one, probes=rollout.max_probes(p))
        label = Outcome(int(res.outcome)).label
        out[tid] = records.from_rows(row, columns.record_rows(tid, rec), label, False, p)
    return out


_MODELS: dict = {}
_LOCK = threading.Lock()


def _model(sweep, trials):
    """(model, object keys, controller names) of a run's replays: every object of
    `trials` in their order and their controllers, on the run's devices; one per process
    for the same objects and controllers."""
    import jax

    from hgjax.host import columns, program, runner

    keys, names = columns.object_keys(trials), columns.controller_names(trials)
    with _LOCK:
        key = (tuple(keys), tuple(names), sweep.path)
        if key not in _MODELS:
            program.enable_compilation_cache()
            scenes = [build_scene(spec, scale) for spec, scale in keys]
            laws = runner.laws_of(sweep, names)
            _MODELS[key] = program.make_model(jax.local_devices(), scenes, controllers=laws)
        return _MODELS[key], keys, names


def prepare(sweep, trials) -> threading.Thread:
    """Compile the replays' programs for `sweep`'s trials (`checks.trials_of`) in a
    thread, beside the trials (`hgjax run` starts it with its first trials): one
    per record length of its geometric experiments, each run once on its experiment's
    first trial. The typical trials' replays (`write_typical`, which waits for the
    thread) then find them compiled (`rollout.traced`). A failure here only leaves them
    to compile."""
    import jax

    from hgjax.host import columns
    from hgjax.trial import rollout

    # JAX's x64 switch may be the caller's own (`jax.enable_x64` is a context of its
    # thread): the thread traces as the caller would, or its program is another.
    x64 = bool(jax.config.jax_enable_x64)

    def compile_all():
        model, keys, names = _model(sweep, trials)
        lengths = {}
        for e in sweep.experiments:
            rows = trials[trials["experiment"] == e.id]
            p = e.params()
            if e.sensing == "geometric" and len(rows):
                lengths.setdefault(rollout.max_probes(p), (p, rows.head(1)))
        for probes, (p, row) in lengths.items():
            one = columns.one_trial(row, keys, names)
            jax.block_until_ready(rollout.traced(model, p, one, probes=probes))

    def run():
        try:
            with jax.enable_x64(x64):
                compile_all()
        except Exception:  # the replays compile it again, and say why if that fails
            pass

    thread = threading.Thread(target=run, name="hgjax-replays", daemon=True)
    thread.start()
    return thread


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
      trial: a trial id or a filter (`analysis.replay.select`).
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
    run = records.load_run(run_dir)
    (r,) = replay(run, [records.select(run.trials, trial)])
    said, warned = [draw.describe(r)], []
    if (differs := records.mismatch(r)) is not None:
        warned.append(f"show: the replay differs from the run: {differs}")
    note = draw_trial(r, out, render)
    if render and note:
        warned.append(f"show: no rendered view: {note}")
    said.append(f"wrote {out}")
    if animate is not None:
        scene = build_scene(r.row["object_spec"], float(r.row["scale"]))
        said.append(f"wrote {_write(write_animation, r, scene.mesh, animate)}")
    return said, warned


def draw_trial(r, out: Path, render: bool = True) -> str | None:
    """The figure of one replayed trial, written to `out`; returns why it has no rendered
    view (None when it has one)."""
    scene = build_scene(r.row["object_spec"], float(r.row["scale"]))
    views, note = [], "not asked for (--no-render)"
    if render:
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


def write_typical(run_dir, workers=None, sweep=None, prepared=None) -> list[Path]:
    """Replay the run's typical trials (`pictures.picks`) and write their pictures and index into
    `RUN_DIR/trials/`; the figures are drawn in `workers` where given. `sweep`: the
    run's, as loaded (default: read from the run); `prepared`: the thread `prepare`
    started for it, waited for before the replays. Returns the pictures written."""
    with profile.part("pictures/load"):
        run = records.load_run(run_dir, sweep)
        # A replay is geometric sensing: physics trials get no pictures yet.
        geometric = [e.id for e in run.sweep.experiments if e.sensing == "geometric"]
        chosen = pictures.picks(run.trials[run.trials["experiment"].isin(geometric)])
    with profile.part("pictures/replays"):  # their program's compile included
        if prepared is not None:
            prepared.join()
        replays = replay(run, [p["trial_id"] for p in chosen])
    folder = run.path / pictures.PICTURES
    folder.mkdir(exist_ok=True)
    jobs = [(r, run.path / p["file"]) for r, p in zip(replays, chosen, strict=True)]
    with profile.part("pictures/figures"):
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
    atomic_write(folder / pictures.INDEX, lambda tmp: tmp.write_text(text))
    return [path for _, path in jobs]
