"""Running a sweep: chunks of trials through one compiled rollout, saved as they finish.

The run directory holds the sweep it was made from (`sweep.toml`), one parquet file per
finished chunk (`chunks/`), and, once every trial is in, `trials.parquet`, `run.json`
and the report. A rerun of the same command into the same directory runs only the
trials that have no chunk yet; a different sweep is refused. Each trial's result
depends on its own inputs alone, so chunking, batch size, device count and resumption
change nothing in the table.

Every object of a sweep is padded to the same triangle count and goes to the rollout in
one stack, each trial naming its own; every chunk is padded to the same batch size. So
the whole sweep runs on one compiled program per process, and a chunk mixes objects.
"""

from __future__ import annotations

import json
import os
import platform
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hgjax import __version__
from hgjax.errors import UserError
from hgjax.host.sweep import Sweep, expand
from hgjax.host.workers import Workers
from hgjax.trial import geometry, kinematics, rollout
from hgjax.trial.params import ControllerParams
from scenes.scene import FINGERS, build_scene

TRIANGLE_BUCKET = 512
"""Triangle counts are padded up to a multiple of this, so similar meshes share a program."""


def padded(triangles: int) -> int:
    """A triangle count rounded up to a multiple of `TRIANGLE_BUCKET`."""
    return -(-triangles // TRIANGLE_BUCKET) * TRIANGLE_BUCKET


def enable_compilation_cache() -> None:
    """Keep compiled programs on disk (`$HGJAX_CACHE/xla`): a rerun or a resumed run of
    the same shapes loads its program instead of compiling it again."""
    root = Path(os.environ.get("HGJAX_CACHE", Path.home() / ".cache" / "hgjax"))
    jax.config.update("jax_compilation_cache_dir", str(root / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


DEFAULT_CHUNK = {"cpu": 1024, "gpu": 16384}
"""Trials per chunk and device when neither the sweep nor the command says: on a GPU a
probe of 16,384 trials costs about 3 times one of 2,800 (H100), so bigger is faster."""


POOL_LANES = {"cpu": (16, 16), "gpu": (512, 4096)}
"""(fewest, most) lanes per device of the lane pool when the command does not say — on
the CPU per core, the machine's cores shared among its devices: a chunk gets one lane
per `POOL_MIN_CHUNK` of its trials, at most the most; with fewer lanes than the fewest
it steps as one batch (so does a platform not listed).
Measured (PERFORMANCE.md): on the 2-core CPU 32 lanes ran 144 concave-cube trials 2.0×
faster than one batch (the pool compiles longer there, hence no pool below 128 trials);
on the H100's 16-core host 200 trials ran 2.2× faster as one batch than on 32 lanes
(XLA spreads a batch over the cores), hence lanes per core; on an H100, 16,384 trials on
4,096 lanes 1.27× and 2,800 on 933 lanes 1.09× faster than one batch."""
POOL_MIN_CHUNK = 4


def pool_bounds(platform: str, devices: int = 1) -> tuple[int, int]:
    """`POOL_LANES` of a device of `platform`, one of `devices` on this machine."""
    fewest, most = POOL_LANES.get(platform, (0, 0))
    if platform == "cpu":
        cores = max(1, (os.cpu_count() or 1) // devices)
        fewest, most = fewest * cores, most * cores
    return fewest, most


def default_lanes(devices, chunk: int) -> int | None:
    """Lanes of the lane pool for a chunk of `chunk` trials on `devices` when the
    command does not say (None: step the chunk as one batch)."""
    fewest, most = pool_bounds(devices[0].platform, len(devices))
    per = min(most, chunk // len(devices) // POOL_MIN_CHUNK)
    if per < max(fewest, 1):
        return None
    return per * len(devices)


def default_chunk(devices) -> int:
    return DEFAULT_CHUNK.get(devices[0].platform, DEFAULT_CHUNK["cpu"]) * len(devices)


def base_params(sweep: Sweep) -> ControllerParams:
    """The sweep's controller parameters, before any experiment's own; step size and
    controller come per trial."""
    return ControllerParams(**sweep.controller, noise_rad=sweep.noise_rad)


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


def object_keys(trials: pd.DataFrame) -> list[tuple[str, float]]:
    """The sweep's objects, (object_spec, scale), in order of first appearance: the order
    of the rollout's stack of meshes."""
    return list(dict.fromkeys(zip(trials["object_spec"], trials["scale"], strict=True)))


def trial_inputs(rows: pd.DataFrame, size: int, keys=None, dtype=np.float32) -> rollout.TrialInputs:
    """Per-trial inputs of `rows`, padded to `size` by repeating the first row.

    keys: the `object_keys` of the stack the rollout gets (None: a stack of one).
    """
    idx = np.concatenate([np.arange(len(rows)), np.zeros(size - len(rows), int)])
    r = rows.iloc[idx]
    if keys is None:
        obj = np.zeros(size, np.int32)
    else:
        index = {key: i for i, key in enumerate(keys)}
        pairs = zip(r["object_spec"], r["scale"], strict=True)
        obj = np.array([index[key] for key in pairs], np.int32)
    return rollout.TrialInputs(
        quat=jnp.asarray(r[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy(), dtype),
        pos=jnp.asarray(r[["pos_x", "pos_y", "pos_z"]].to_numpy(), dtype),
        step_size=jnp.asarray(r["step_size_mm"].to_numpy() / 1000.0, dtype),
        switching=jnp.asarray(r["controller"].to_numpy() == "switching"),
        seed=jnp.asarray(rollout.seed_words(r["seed"].to_numpy())),
        obj=jnp.asarray(obj),
    )


def result_columns(res: rollout.Result, n: int) -> dict[str, np.ndarray]:
    """The first n trials of a batched `Result` as trials.parquet columns."""
    res = jax.tree.map(lambda a: np.asarray(a)[:n], res)
    outcome = np.asarray(rollout.OUTCOMES)[res.outcome]
    cols = {
        "success": outcome == "done",
        "outcome": outcome,
        "time_s": res.time_s.astype(float),
        "n_probes": res.n_probes.astype(int),
        "recoveries": res.recoveries.astype(int),
        "force_residual": res.force_residual.astype(float),
        "moment_residual": res.moment_residual.astype(float),
        "spread_steps": res.spread_steps.astype(float),
    }
    for i, f in enumerate(FINGERS):
        for j, axis in enumerate("xyz"):
            cols[f"contact_{f}_{axis}"] = res.x[:, i, j].astype(float)
            cols[f"normal_{f}_{axis}"] = res.n[:, i, j].astype(float)
    return cols


def batch_function(devices: list, lanes: int | None = None):
    """The batched rollout over `devices`, and how to place its arguments there.

    The rollout is fn(hand, objects, inputs, params, count): `count` (int32) is how many
    of the chunk's trials are real, the rest padding it to the compiled size.
    lanes: None steps every trial of a chunk at once (`rollout.batch`, padding included);
    a number, a lane pool of that many lanes in all (`rollout.pool`), shared among the
    devices, which runs no padding.
    One device: plain `jit`. Several: `shard_map` over a `Mesh` of the trial axis, each
    device running its own share (its own while loop) on replicated scene data.
    """
    if lanes is None:

        def fn(hand, objects, inputs, params, count):
            return rollout.batch(hand, objects, inputs, params)
    else:
        width = max(1, lanes // len(devices))

        def fn(hand, objects, inputs, params, count):
            return rollout.pool(hand, objects, inputs, params, width, count=count)

    if len(devices) == 1:
        return jax.jit(fn), lambda *args: args
    mesh = Mesh(np.asarray(devices), ("trials",))
    trials, whole = PartitionSpec("trials"), PartitionSpec()

    def share(hand, objects, inputs, params, count):
        """A device's share: its block of the trials, and how many of them are real."""
        size = inputs.step_size.shape[0]
        mine = jnp.clip(count - jax.lax.axis_index("trials") * size, 0, size)
        return fn(hand, objects, inputs, params, mine)

    sharded = jax.shard_map(
        share,
        mesh=mesh,
        in_specs=(whole, whole, trials, whole, whole),
        out_specs=trials,
        check_vma=False,
    )
    rep, split = NamedSharding(mesh, whole), NamedSharding(mesh, trials)

    def place(hand, objects, inputs, params, count):
        return (
            jax.device_put(hand, rep),
            jax.device_put(objects, rep),
            jax.device_put(inputs, split),
            jax.device_put(params, rep),
            jax.device_put(count, rep),
        )

    return jax.jit(sharded), place


class Program:
    """One compiled rollout for a stack of objects and a batch size (compile timed apart).

    lanes: as in `batch_function`; a pool at least as wide as the chunk is one batch.
    """

    def __init__(self, devices, hand, objects, inputs, params, lanes: int | None = None):
        t0 = time.perf_counter()
        self.size = inputs.step_size.shape[0]
        if lanes is not None and lanes >= self.size:
            lanes = None
        self.lanes = lanes
        fn, self.place = batch_function(devices, lanes)
        args = self.place(hand, objects, inputs, params, jnp.int32(self.size))
        self.compiled = fn.lower(*args).compile()
        self.compile_s = time.perf_counter() - t0

    def __call__(self, hand, objects, inputs, params, count: int | None = None):
        """Results of the chunk `inputs`, whose first `count` trials are real (default all)."""
        count = jnp.int32(self.size if count is None else count)
        return jax.block_until_ready(
            self.compiled(*self.place(hand, objects, inputs, params, count))
        )


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, path)


def claim(out: Path, sweep: Sweep) -> None:
    """Make `out` the run directory of `sweep`, or check that it already is."""
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: --out must be a directory, and this is a file")
    out.mkdir(parents=True, exist_ok=True)
    saved = out / "sweep.toml"
    if saved.exists():
        if saved.read_text() != sweep.text:
            raise UserError(
                f"{out}: this directory holds a run of a different sweep ({saved}); "
                "use another --out or remove it"
            )
    else:
        _atomic_write(saved, lambda p: p.write_text(sweep.text))
    (out / "chunks").mkdir(exist_ok=True)


def finished_chunks(out: Path) -> pd.DataFrame:
    files = sorted((out / "chunks").glob("*.parquet"))
    if not files:
        return pd.DataFrame()
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def run_sweep(
    sweep: Sweep,
    out: Path,
    chunk_size: int | None = None,
    progress: bool = True,
    process: tuple[int, int] = (0, 1),
    report: bool = True,
    on_all_done=None,
    lanes: int | None = None,
    workers: Workers | None = None,
) -> Path:
    """Run every trial of `sweep` that `out` lacks, then write the table and report.

    Args:
      sweep: the loaded sweep.
      out: the run directory (created, or continued).
      chunk_size: trials per batch (default: the sweep's `[run] chunk_size`, else
        `default_chunk` of the devices).
      progress: show a progress bar over trials on stderr.
      process: (index, count) of this process among several sharing the run
        directory (multi-host); each runs every count-th chunk.
      report: write summary, statistics, figures and report.md at the end.
      on_all_done: called in every process once every chunk is in (multi-host: leave
        the distributed runtime together, before process 0 writes the results).
      lanes: lanes of the lane pool that steps each chunk (default: `default_lanes`).
      workers: `workers.report_workers()` to write the report in (default: this process).
        Started before the run, their imports overlap its compile and trials.
    """
    from tqdm import tqdm

    t_start = time.perf_counter()
    enable_compilation_cache()
    out = Path(out)
    claim(out, sweep)
    trials = expand(sweep)
    done = finished_chunks(out)
    done_ids = set(done["trial_id"]) if len(done) else set()
    n_todo = int((~trials["trial_id"].isin(done_ids)).sum())
    devices = jax.local_devices()
    print(f"devices: {len(devices)} ({devices[0].platform})", flush=True)

    keys = object_keys(trials)
    scenes = {key: build_scene(*key) for key in keys}
    pad = padded(max(len(s.mesh.faces) for s in scenes.values()))
    objects = geometry.stack([scenes[key].triangles(pad_to=pad) for key in keys])
    size = min(chunk_size or sweep.chunk_size or default_chunk(devices), len(trials))
    size = -(-size // len(devices)) * len(devices)
    hand = kinematics.make_hand()
    program = None
    index, count = process
    # Every process (and every rerun) cuts the same chunks; one whose trials are all done
    # is skipped.
    chunks = cut_chunks(sweep, trials, size)
    mine = [(c, p) for c, p in chunks[index::count] if not set(c["trial_id"]) <= done_ids]
    with tqdm(
        total=sum(len(c) for c, _ in mine),
        unit="trial",
        disable=not progress,
        desc=f"{sweep.name}",
        dynamic_ncols=True,
    ) as bar:
        for rows, params in mine:
            inputs = trial_inputs(rows, size, keys)
            if program is None:
                bar.set_postfix_str("compiling")
                program = Program(
                    devices, hand, objects, inputs, params, lanes or default_lanes(devices, size)
                )
                bar.set_postfix_str(f"compiled in {program.compile_s:.1f} s")
            res = program(hand, objects, inputs, params, len(rows))
            table = rows.assign(**result_columns(res, len(rows)))
            first, last = int(rows["trial_id"].iloc[0]), int(rows["trial_id"].iloc[-1])
            path = out / "chunks" / f"{first:07d}-{last:07d}.parquet"
            _atomic_write(path, lambda p, t=table: t.to_parquet(p, index=False))
            bar.update(len(rows))
    table = _wait_for_all(out, trials, count)  # every process: all chunks are in
    if on_all_done is not None:
        on_all_done()
    if index != 0:
        return out
    _atomic_write(out / "trials.parquet", lambda p: table.to_parquet(p, index=False))
    info = run_info(
        len(trials),
        n_todo,
        time.perf_counter() - t_start,
        program.compile_s if program else None,
        size,
        pad,
        devices,
        program.lanes if program else None,
    )
    _atomic_write(out / "run.json", lambda p: p.write_text(json.dumps(info, indent=2)))
    if sweep.record:
        write_records(out, sweep, trials, objects, keys, hand)
    if report:
        from hgjax.analysis.report import write_report

        t_report = time.perf_counter()
        write_report(out, workers)
        t_end = time.perf_counter()
        compile_s = f"compile {info['compile_s']:.1f} s, " if program else ""
        print(
            f"{len(trials)} trials in {t_end - t_start:.1f} s ({compile_s}report "
            f"{t_end - t_report:.1f} s)",
            flush=True,
        )
    return out


def _wait_for_all(out: Path, trials: pd.DataFrame, count: int, timeout_s: float = 3600.0):
    """All trials' rows in trial order; with several processes, wait for the others' chunks."""
    t0 = time.perf_counter()
    while True:
        done = finished_chunks(out)
        if len(done) and set(done["trial_id"]) >= set(trials["trial_id"]):
            break
        if count == 1 or time.perf_counter() - t0 > timeout_s:
            raise UserError(f"{out}: chunks are missing for some trials; rerun to finish them")
        time.sleep(1.0)
    done = done.drop_duplicates("trial_id").sort_values("trial_id", ignore_index=True)
    return done[list(trials.columns) + [c for c in done.columns if c not in trials.columns]]


def run_info(n_trials, n_run, wall_s, compile_s, batch, triangles, devices, lanes) -> dict:
    import mujoco

    return {
        "trials": n_trials,
        "trials_run_now": n_run,
        "wall_s": round(wall_s, 3),
        "compile_s": None if compile_s is None else round(compile_s, 3),
        "batch": batch,
        "lanes": lanes,
        "triangles_padded": triangles,
        "device": f"{len(devices)} x {devices[0].device_kind}",
        "devices": len(devices),
        "versions": {
            "hgjax": __version__,
            "jax": jax.__version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
        },
    }


def write_records(out, sweep, trials, objects, keys, hand) -> None:
    """Whole per-probe records of the first `sweep.record` trials of each experiment."""
    frames = []
    for exp in sweep.experiments:
        exp_rows = trials[trials["experiment"] == exp.id]
        params = exp.params()
        trace = jax.jit(partial(rollout.trace, probes=rollout.max_probes(params)))
        for _, row in exp_rows.head(sweep.record).iterrows():
            one = jax.tree.map(lambda a: a[0], trial_inputs(row.to_frame().T, 1, keys))
            _, rec = trace(hand, objects, one, params)
            rec = jax.tree.map(np.asarray, rec)
            last = int(np.argmax(rec.status != rollout.Status.RUNNING)) + 1
            for i, f in enumerate(FINGERS):
                frames.append(
                    pd.DataFrame(
                        {
                            "trial_id": row["trial_id"],
                            "probe": np.arange(last),
                            "finger": f,
                            "x": rec.x[:last, i, 0],
                            "y": rec.x[:last, i, 1],
                            "z": rec.x[:last, i, 2],
                            "nx": rec.n[:last, i, 0],
                            "ny": rec.n[:last, i, 1],
                            "nz": rec.n[:last, i, 2],
                            "phase": rec.phase[:last, i],
                            "force_residual": rec.force_residual[:last],
                            "moment_residual": rec.moment_residual[:last],
                            "t": rec.t[:last],
                        }
                    )
                )
    table = pd.concat(frames, ignore_index=True)
    _atomic_write(out / "records.parquet", lambda p: table.to_parquet(p, index=False))
