"""Running a sweep: chunks of trials through one compiled program, saved as they finish.

`run_sweep` is the story of a run. The sweep is checked before anything is written
(`checks`); the run directory keeps what each chunk finished, so a rerun of the same
command runs only the trials that have no chunk yet (`rundir`); every object of the
sweep's geometric experiments goes to the program in one stack and every chunk is padded
to one batch size, so they all run on one compiled program per process (`program`), and
a chunk mixes objects. Physics sensing adds a program per object (`program_groups`).
Each trial's result depends on its own inputs alone, so chunking, batch size, device
count and resumption change nothing in the table.
"""

from __future__ import annotations

import functools
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from hgjax import profile
from hgjax.host import checks, columns, controllers, program, rundir, warm
from hgjax.host.sweep import Sweep
from hgjax.names import CONTROLLERS
from hgjax.trial import rollout
from hgjax.trial.model import Model
from hgjax.trial.params import ControllerParams


def run_sweep(
    sweep: Sweep,
    out: Path,
    chunk_size: int | None = None,
    progress: bool = True,
    process: tuple[int, int] = (0, 1),
    report: bool = True,
    lanes: int | None = None,
    started: warm.Started | None = None,
    beside=None,
    workers=None,
    compiling=None,
) -> Path:
    """Run every trial of `sweep` that `out` lacks, then write the table and report.

    Args:
      sweep: the loaded sweep.
      out: the run directory (created, or continued).
      chunk_size: trials per batch (default: the sweep's `[run] chunk_size`, else
        `program.default_chunk` of the devices).
      progress: show a progress bar over trials on stderr.
      process: (index, count) of this process among several sharing the run
        directory (multi-host); each runs every count-th chunk.
      report: write summary, statistics, figures and report.md at the end.
      lanes: lanes of the lane pool that steps each chunk (default: `default_lanes`).
      started: the first chunk, dispatched by `warm.start` from what an earlier run of
        this sweep, `chunk_size` and `lanes` kept; a run that keeps its start (a fresh
        run directory, `warm.keepable`) keeps it for the next.
      beside: called once with the sweep's trials as the first trials start (their
        program compiled or loaded): work to do while they run.
      workers: `hgjax.host.workers.Workers` to draw the report's figures in, or None.
      compiling: called once, as the first program's XLA compile starts (`Program`), or
        as the first trials start where none is compiled: work for threads while this
        process waits outside Python (`Workers.import_here`).

    Raises:
      UserError: the sweep cannot run (`checks`), or `out` holds another run.
    """
    t_start = time.perf_counter()
    program.enable_compilation_cache()
    if started is not None and started.text != sweep.text:
        started = None  # the file changed since: its chunk is not this sweep's
    with profile.part("sweep"):
        trials = checks.trials_of(sweep)
    # A warm start's chunk ran a sweep whose checks passed; a group it has no model of
    # builds its scenes when it comes to it.
    scenes = functools.cache(partial(checks.scenes_of, sweep, trials))
    if started is None:
        with profile.part("mesh build"):
            scenes()
    out = rundir.claim(out, sweep)  # the first write: the checks have passed
    done = rundir.finished_ids(out)
    with profile.part("backend"):
        devices = jax.local_devices()
    print(f"devices: {len(devices)} ({devices[0].platform})", flush=True)
    names = columns.controller_names(trials)
    laws = laws_of(sweep, names)
    groups = program_groups(sweep, trials)
    keys = [columns.object_keys(rows) for _, rows in groups]  # each program's stack of objects
    sizes = [
        program.chunk_size(devices, chunk_size or sweep.chunk_size, len(rows)) for _, rows in groups
    ]
    index, count = process
    # Every process (and every rerun) cuts the same chunks and skips those all done.
    chunks = [
        (g, rows, params)
        for g, (_, group_rows) in enumerate(groups)
        for rows, params in cut_chunks(sweep, group_rows, sizes[g])
    ]
    mine = [c for c in chunks[index::count] if not set(c[1]["trial_id"]) <= done]
    specs = dict.fromkeys(trials["object_spec"])
    keep = not done and warm.keepable(specs, names, CONTROLLERS, devices, process)
    if started is not None and not (
        keep and _ids(mine[0][1]) == started.first and started.meta["batch"] == sizes[0]
    ):
        started = None  # begun from another run's arguments: run it again the long way
    compiling = _once(compiling)

    def model_of(g: int):
        """The model of program group `g`: its objects' stack, the sweep's controllers."""
        with profile.part("mesh build"):
            built = [scenes()[k] for k in keys[g]]
        with profile.part("model"):
            coacd, rows = groups[g]
            return program.make_model(
                devices, built, controllers=laws, coacd=coacd, trials=len(rows)
            )

    compiled, models, padded = {}, {}, {}
    with _progress(sweep, sum(len(rows) for _, rows, _ in mine), progress) as bar:
        for i, (g, rows, params) in enumerate(mine):
            coacd = groups[g][0]
            if i == 0 and started is not None:
                models[g], padded[g] = started.model, started.meta["triangles"]
                compiled[g] = program.Program.started(started)
                if beside is not None:
                    beside(trials)
                compiling()
                with profile.part("trials"):
                    res = program.result(started.outputs)
                with profile.part("write"):
                    rundir.write_chunk(out, rows.assign(**columns.result_columns(res, len(rows))))
                bar.update(len(rows))
                continue
            if g not in models:
                models[g] = model_of(g)
                padded[g] = int(models[g].objects.v0.shape[1])
            inputs = columns.trial_inputs(rows, sizes[g], keys[g], controllers=names)
            if g not in compiled:
                bar.set_postfix_str("compiling")
                # The lane pool is measured for geometric sensing only: physics steps as one batch.
                cast = models[g].clustered
                wide = None if coacd else lanes or program.default_lanes(devices, sizes[g], cast)
                compiled[g] = program.Program(
                    devices, models[g], params, inputs, wide, compiling=compiling
                )
                bar.set_postfix_str(f"compiled in {compiled[g].compile_s:.1f} s")
                if len(compiled) == 1:
                    profile.mark("first trial")
                    if beside is not None:
                        beside(trials)
                if i == 0 and keep and compiled[g].key is not None:  # for the next run
                    kept = compiled[g].place(models[g], params, inputs, np.int32(len(rows)))
                    start_key = warm.key(sweep.text, chunk_size, lanes, devices)
                    warm.save(start_key, compiled[g], kept, models[g], _ids(rows), padded[g])
            with profile.part("trials"):
                res = compiled[g](models[g], params, inputs, len(rows))
            with profile.part("write"):
                rundir.write_chunk(out, rows.assign(**columns.result_columns(res, len(rows))))
            bar.update(len(rows))
    with profile.part("write"):
        table = rundir.wait_for_all(out, trials, count)  # every process: all chunks are in
    if index != 0:
        return out
    with profile.part("write"):
        rundir.write_table(out, table)
        ran = int((~trials["trial_id"].isin(done)).sum())
        info = rundir.write_info(
            out, **_info(t_start, len(trials), ran, max(sizes), compiled, padded, devices)
        )
    if sweep.record and groups and groups[0][0] is None:  # physics trials keep no records yet
        # The geometric program's model, built again only when this process has none
        # (it ran none of it, or a warm start gave it the model's arrays alone).
        model = models.get(0)
        if not isinstance(model, Model):
            model = model_of(0)
        write_records(out, sweep, groups[0][1], model, keys[0], names)
    if report:
        _report(out, t_start, info["compile_s"], len(trials), workers)
    return out


def _once(fn):
    """`fn` (or nothing, where None) the first time it is called, then nothing."""
    pending = [fn] if fn is not None else []

    def call() -> None:
        if pending:
            pending.pop()()

    return call


def laws_of(sweep: Sweep, names: list[str]):
    """The controllers `names` (`columns.controller_names`) mean in `sweep`, in order."""
    base = None if sweep.path is None else sweep.path.parent
    return [controllers.resolve(name, base) for name in names]


def program_groups(sweep: Sweep, trials: pd.DataFrame):
    """The trials of each compiled program, [(coacd, rows)], rows in expansion order:
    every geometric trial in one (coacd None; one stack of all their objects), then the
    physics trials of each object and decomposition (`Experiment.coacd`) in their own,
    since a physics model holds one object (`program.make_model`)."""
    coacd = {e.id: e.coacd() for e in sweep.experiments}
    keys = [
        None if coacd[e] is None else (coacd[e], spec, scale)
        for e, spec, scale in zip(
            trials["experiment"], trials["object_spec"], trials["scale"], strict=True
        )
    ]
    order = [None] * (None in keys) + list(dict.fromkeys(k for k in keys if k is not None))
    at = {key: [] for key in order}
    for i, key in enumerate(keys):
        at[key].append(i)
    return [(None if key is None else key[0], trials.iloc[at[key]]) for key in order]


def cut_chunks(sweep: Sweep, trials: pd.DataFrame, size: int):
    """The sweep's chunks, (rows, params): runs of at most `size` trials in expansion
    order, each within one set of controller parameters (experiments that share theirs
    share chunks). The parameters are data to the compiled program, so every chunk runs
    on the same one. Cut from the whole sweep, the same for every process and rerun."""
    params = {e.id: e.params() for e in sweep.experiments}
    ids: dict[ControllerParams, int] = {}
    group = np.array([ids.setdefault(params[e], len(ids)) for e in trials["experiment"]])
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    ends = np.r_[starts[1:], len(trials)]
    chunks = []
    for a, b in zip(starts, ends, strict=True):
        p = params[trials["experiment"].iloc[a]]
        chunks += [(trials.iloc[i : min(i + size, b)], p) for i in range(a, b, size)]
    return chunks


def _ids(rows: pd.DataFrame) -> tuple[int, int]:
    """A chunk's first and last trial ids."""
    return int(rows["trial_id"].iloc[0]), int(rows["trial_id"].iloc[-1])


def _info(t_start, n_trials, n_run, size, compiled, padded, devices) -> dict:
    """What `run.json` says of the run, before the versions. `compiled`, `padded`: this
    process's `program.Program`s and their models' padded triangle counts by group (none
    when every trial was done)."""
    programs = list(compiled.values())
    return {
        "trials": n_trials,
        "trials_run_now": n_run,
        "wall_s": round(time.perf_counter() - t_start, 3),
        "compile_s": round(sum(p.compile_s for p in programs), 3) if programs else None,
        "program_cached": all(p.cached for p in programs) if programs else None,
        "batch": size,
        "lanes": programs[0].lanes if programs else None,
        "triangles_padded": max(padded.values(), default=None),
        "device": f"{len(devices)} x {devices[0].device_kind}",
        "devices": len(devices),
    }


def _progress(sweep: Sweep, total: int, show: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", disable=not show, desc=sweep.name, dynamic_ncols=True)


def _report(out: Path, t_start: float, compile_s: float | None, n: int, workers=None) -> None:
    from hgjax.analysis.report import write_report

    t_report = time.perf_counter()
    with profile.part("report"):
        write_report(out, workers)
    t_end = time.perf_counter()
    compiled = "" if compile_s is None else f"compile {compile_s:.1f} s, "
    print(
        f"{n} trials in {t_end - t_start:.1f} s ({compiled}report {t_end - t_report:.1f} s)",
        flush=True,
    )


def write_records(out: Path, sweep: Sweep, trials: pd.DataFrame, model, keys, names) -> None:
    """Whole per-probe records of the first `sweep.record` trials of each experiment."""
    frames = []
    for exp in sweep.experiments:
        params = exp.params()
        probes = rollout.max_probes(params)
        for _, row in trials[trials["experiment"] == exp.id].head(sweep.record).iterrows():
            one = columns.one_trial(row.to_frame().T, keys, names)
            _, rec = rollout.traced(model, params, one, probes=probes)
            frames.append(columns.record_rows(int(row["trial_id"]), rec))
    rundir.write_table(out, pd.concat(frames, ignore_index=True), "records.parquet")
