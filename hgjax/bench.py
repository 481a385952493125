"""`hgjax bench`: the same trials through every path, side by side, in one invocation.

Paths: (1) the serial reference — NumPy controller + MuJoCo C, one trial after another;
(2) that reference over every CPU core (multiprocessing); (3) hgjax on the CPU, the
trials as one batch and on a lane pool; (4) hgjax on the GPU when there is one, on a lane
pool with each cast (brute force and through the clusters, side by side: the model's
`clustered`) and as one batch. The trials are the study's concave-cube experiment, or
with `--study` every trial of the study (`sweeps/paper.toml`, all six experiments, as
`hgjax run` runs them: one model of all their objects, chunks cut by their parameters),
or a fixed, evenly spread subset of either; the CPU references run a fixed subset of
those trials, since their cost per trial does not depend on how many run, and hgjax on
the CPU runs that subset and, on its lane pool, every trial too (a pool's cost per trial
does depend on how many: `cpu_rows`). Every path reports
trials/s and probes/s with compile time apart, peak memory, its ratio to the serial
reference, and how many of the shared trials end with the same outcome.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import resource
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import trimesh

from hgjax.host import checks, program, runner
from hgjax.host.columns import controller_names, object_keys, result_columns, trial_inputs
from hgjax.host.sweep import expand, load_sweep, metres
from hgjax.host.workers import one_thread
from hgjax.trial import geometry, rollout
from hgjax.trial.kinematics import make_hand
from hgjax.trial.model import Model
from scenes.scene import build_scene
from scenes.triangles import padded, stack, triangles_from_mesh

PAPER = Path(__file__).resolve().parent.parent / "sweeps" / "paper.toml"
EXPERIMENT = "concave_cube"
RAYS_PER_PROBE = 12
"""Rays cast per probe: translate, approach and wrap, plus three links, for each finger."""
FLOPS_PER_TEST = 40
"""Floating-point operations of one ray–triangle test (two crosses, three dots, compares)."""
FLOPS_PER_BOX = 16
"""Of one ray–box slab test (three axes: two products, min/max), with its share of the
repeated min that picks the nearest boxes."""
HOPPER_FP32_FLOPS = 67e12
"""NVIDIA H100 SXM and H200 SXM peak non-tensor FP32 rate (vendor datasheets: the same
chip, 67 TFLOP/s); the bench's GPUs so far were these."""
CAST_NAMES = {True: "clustered cast", False: "brute-force cast"}


def concave_cube_trials(n: int | None) -> pd.DataFrame:
    """The study's concave-cube experiment's trials, or `n` of them evenly spread."""
    trials = expand(load_sweep(PAPER))
    return spread(trials[trials["experiment"] == EXPERIMENT], n)


def study_trials(n: int | None) -> pd.DataFrame:
    """Every trial of the study, or `n` of them evenly spread (each experiment's share
    as in the study: the trials are in expansion order, experiment by experiment)."""
    return spread(expand(load_sweep(PAPER)), n)


def spread(trials: pd.DataFrame, n: int | None) -> pd.DataFrame:
    """`trials`, or `n` of them evenly spread through their order."""
    if n is not None and n < len(trials):
        trials = trials.iloc[np.linspace(0, len(trials) - 1, n).round().astype(int)]
    return trials.reset_index(drop=True)


_WORKER = {}


def _reference(key: tuple[str, float]):
    """The scene of an object (spec, scale) and the reference's hand on it, built once
    per process."""
    from hgjax.reference import serial

    if key not in _WORKER:
        scene = build_scene(*key)
        _WORKER[key] = scene, serial.SerialHand(scene)
    return _WORKER[key]


def _params(experiment: str):
    """The controller parameters of one of the study's experiments."""
    if "params" not in _WORKER:
        _WORKER["params"] = {e.id: e.params() for e in load_sweep(PAPER).experiments}
    return _WORKER["params"][experiment]


def _worker_init(keys):
    """Build each object's scene once per worker process, outside the timed part."""
    jax.config.update("jax_platforms", "cpu")  # a worker process never touches the GPU
    one_thread()  # a core each, as a careful researcher would run them
    for key in keys:
        _reference(key)
    _params(EXPERIMENT)  # the sweep's parameters read here too, not in the timed part


def _serial_worker(rows: list[dict]) -> list[tuple[int, str, int]]:
    from hgjax.reference import serial

    out = []
    for r in rows:
        scene, hand = _reference((r["object_spec"], r["scale"]))
        quat = [r["quat_w"], r["quat_x"], r["quat_y"], r["quat_z"]]
        res = serial.simulate(
            scene,
            quat,
            [r["pos_x"], r["pos_y"], r["pos_z"]],
            metres(r["step_size_mm"]),
            r["controller"],
            r["seed"],
            _params(r["experiment"]),
            hand,
        )
        out.append((r["trial_id"], res.outcome.label, res.n_probes))
    return out


def run_serial(rows: pd.DataFrame, workers: int):
    """Outcomes, wall time and peak memory (MiB) of the reference on `workers` processes,
    one BLAS thread each (`workers.ONE_THREAD`); the serial reference is one such process.

    Worker start-up (imports, building the scenes) is left out of the time: what is
    measured is the trials, as a researcher's long run would see them.
    """
    records = rows.to_dict("records")
    parts = [records[i::workers] for i in range(workers)]
    spawn = mp.get_context("spawn")
    with spawn.Pool(workers, initializer=_worker_init, initargs=(object_keys(rows),)) as pool:
        pool.map(_serial_worker, [[] for _ in range(workers)])  # wait for every worker
        t0 = time.perf_counter()
        out = [x for part in pool.map(_serial_worker, parts) for x in part]
        wall = time.perf_counter() - t0
    table = pd.DataFrame(out, columns=["trial_id", "outcome", "n_probes"]).set_index("trial_id")
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 * workers
    return table, wall, rss


def run_hgjax(rows, devices, batch: int | None = None, lanes=None, mesh=None, clusters=None):
    """Outcomes, wall time after compile, compile time and peak device memory (MiB) of
    the trials `rows` on `devices` (a list: one device, or several sharing each batch as
    the runner's program does).

    batch: trials per call (default all of `rows`), at most all of them, rounded up to a
      multiple of the devices (`program.chunk_size`).
    lanes: the lane pool's width in all (`program.Program`); None steps each batch whole.
    mesh: (vertices, faces) in place of the object's own (trials of one object only).
    clusters: True or False casts through the clusters or by brute force on the
      devices; None, their default (`program.clustered`).

    The program is the runner's (`runner.run_sweep`): one model of every object of
    `rows` (study trials in expansion order), the chunks cut where the controller
    parameters change (`runner.cut_chunks`), all on the one compiled program.
    """
    sweep = load_sweep(PAPER)
    device = devices[0]
    cast = program.clustered(device.platform, len(rows)) if clusters is None else clusters
    names = controller_names(rows)
    laws = runner.laws_of(sweep, names)
    with jax.default_device(device):
        if mesh is None:
            keys = object_keys(rows)
            scenes = checks.scenes_of(sweep, rows)
            built = [scenes[k] for k in keys]
            model = program.make_model(devices, built, clusters=cast, controllers=laws)
        else:
            keys, (vertices, faces) = None, mesh
            objects = stack([triangles_from_mesh(vertices, faces, padded(len(faces)))])
            model = Model(hand=make_hand(), objects=objects, clustered=cast)
            model = model.with_controllers(laws)
        size = program.chunk_size(devices, batch or len(rows), len(rows))
        chunks = runner.cut_chunks(sweep, rows, size)
        inputs = [trial_inputs(c, size, keys, controllers=names) for c, _ in chunks]
        first = chunks[0][1]
        compiled = program.Program(devices, model, first, inputs[0], lanes, disk=False)
        compiled(model, first, inputs[0])  # warm: the first call moves the constants
        t0 = time.perf_counter()
        cols = [
            result_columns(compiled(model, params, i, len(c)), len(c))
            for (c, params), i in zip(chunks, inputs, strict=True)
        ]
        wall = time.perf_counter() - t0
    table = pd.DataFrame({k: np.concatenate([c[k] for c in cols]) for k in ("outcome", "n_probes")})
    table.index = rows["trial_id"].to_numpy()
    stats = device.memory_stats() or {}
    peak = (
        stats.get("peak_bytes_in_use", 0) / 2**20
        or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    )
    return table, wall, compiled.compile_s, peak


def pool_lanes(devices, n: int, clustered: bool) -> int:
    """The pool width in all that the runner's policy gives `n` trials on `devices` with
    that cast (`program.pool_width`, for each device), also where the runner would step
    so few as one batch: the bench shows the pool anyway."""
    per = program.pool_width(devices[0].platform, clustered, n, len(devices))
    return max(rollout.WIDTH, per) * len(devices)


@dataclasses.dataclass
class Row:
    """One path of the bench and what it measured."""

    path: str
    platform: str | None  # the device's platform; None for the CPU references
    table: pd.DataFrame  # outcome and n_probes per trial id
    wall_s: float
    compile_s: float | None
    peak_mib: float
    cast: str | None = None
    agreement: float = float("nan")  # share of shared trials with the serial outcome
    ratio_to_serial: float = float("nan")
    ratio_to_all_cores: float = float("nan")

    @property
    def trials(self) -> int:
        return len(self.table)

    @property
    def trials_per_s(self) -> float:
        return self.trials / self.wall_s

    @property
    def probes_per_s(self) -> float:
        return int(self.table["n_probes"].sum()) / self.wall_s

    def summary(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del out["table"]
        return out | {k: getattr(self, k) for k in ("trials", "trials_per_s", "probes_per_s")}


def reference_rows(rows: pd.DataFrame, cores: int) -> list[Row]:
    """The serial reference on one process, then on every core."""
    out = []
    for workers, name in ((1, "serial NumPy + MuJoCo C (1 core)"),
                          (cores, f"same, multiprocessing ({cores} cores)")):  # fmt: skip
        table, wall, mem = run_serial(rows, workers)
        out.append(Row(name, None, table, wall, None, mem))
    return out


def cpu_rows(rows: pd.DataFrame, every: pd.DataFrame | None = None) -> list[Row]:
    """hgjax on the CPU's devices (one per core in `hgjax bench`, `cores.every_core`),
    as one batch and on a lane pool, with the CPU's cast, on the references' trials
    `rows`; and the lane pool on `every` trial (the GPU's), where there are more.

    A lane pool's cost per trial may depend on how many trials it runs, the references'
    does not: on few trials its last ones (the slowest, up to three times the mean
    probes) run on lanes mostly idle, which a run's chunks of thousands do not pay. The
    pool on every trial is what a run gets per trial (on the 2-core CPU, PERFORMANCE.md
    v21, no more than on the subset)."""
    cpus = jax.devices("cpu")
    clusters = program.clustered("cpu", len(rows))
    cast = CAST_NAMES[clusters]
    lanes = pool_lanes(cpus, len(rows), clusters)
    on = f"{len(cpus)} devices" if len(cpus) > 1 else "1 device"
    out = [
        Row(name, "cpu", *run_hgjax(rows, cpus, lanes=width), cast=cast)
        for name, width in (
            (f"hgjax, CPU ({on}), one batch", None),
            (f"hgjax, CPU ({on}), {lanes}-lane pool", lanes),
        )
    ]
    if every is not None and len(every) > len(rows):
        wide = pool_lanes(cpus, len(every), clusters)
        name = f"hgjax, CPU ({on}), {wide}-lane pool, all trials"
        out.append(Row(name, "cpu", *run_hgjax(every, cpus, lanes=wide), cast=cast))
    return out


def gpu_rows(rows: pd.DataFrame, gpu) -> list[Row]:
    """hgjax on a GPU: the lane pool with each cast side by side, each on the lanes the
    runner gives it, the default for so many trials first (`program.clustered`), then one
    batch with the default."""
    default = program.clustered(gpu.platform, len(rows))
    out = []
    for clusters in (default, not default):
        lanes = pool_lanes([gpu], len(rows), clusters)
        name = f"hgjax, GPU, {lanes}-lane pool, {CAST_NAMES[clusters]}"
        run = run_hgjax(rows, [gpu], lanes=lanes, clusters=clusters)
        out.append(Row(name, gpu.platform, *run, cast=CAST_NAMES[clusters]))
    run = run_hgjax(rows, [gpu])
    out.append(Row(f"hgjax, GPU ({gpu.device_kind})", gpu.platform, *run, cast=CAST_NAMES[default]))
    return out


def compare(results: list[Row]) -> None:
    """Each row's agreement with the serial reference (the first row), on the trials they
    share, and its speed against the serial reference and against all cores (the second)."""
    serial, cores = results[0], results[1]
    for r in results:
        shared = serial.table.index.intersection(r.table.index)
        same = serial.table.loc[shared, "outcome"] == r.table.loc[shared, "outcome"]
        r.agreement = float(np.mean(same))
        r.ratio_to_serial = r.trials_per_s / serial.trials_per_s
        r.ratio_to_all_cores = r.trials_per_s / cores.trials_per_s


def print_table(results: list[Row]) -> None:
    print(
        f"\n{'path':<44} {'trials':>6} {'trials/s':>10} {'probes/s':>11} {'compile s':>9} "
        f"{'peak MiB':>9} {'x serial':>9} {'x cores':>8} {'agree':>7}"
    )
    for r in results:
        comp = "-" if r.compile_s is None else f"{r.compile_s:.1f}"
        print(
            f"{r.path:<44} {r.trials:>6} {r.trials_per_s:>10.1f} "
            f"{r.probes_per_s:>11.0f} {comp:>9} {r.peak_mib:>9.0f} "
            f"{r.ratio_to_serial:>9.1f} {r.ratio_to_all_cores:>8.1f} {r.agreement:>7.1%}"
        )


def cast_rate(r: Row, pad: int) -> str:
    """What one GPU row's casts did, on objects padded to `pad` triangles: rays/s,
    ray–triangle tests/s and the share of an H100's or H200's FP32 peak they took (kinematics
    and the rest of a probe not counted)."""
    rays = r.probes_per_s * RAYS_PER_PROBE
    if r.cast == CAST_NAMES[True]:
        boxes = pad // geometry.CLUSTER
        per_ray = geometry.NEAREST_CLUSTERS * geometry.CLUSTER
        how = f"{boxes} cluster boxes and {per_ray} of the {pad} triangles"
    else:
        boxes, per_ray = 0, pad
        how = f"all {pad} triangles (brute force)"
    flops = rays * (per_ray * FLOPS_PER_TEST + boxes * FLOPS_PER_BOX)
    return (
        f"GPU ({r.path}): {rays:.3g} rays/s ({RAYS_PER_PROBE} a probe), each tested "
        f"against {how}: {rays * per_ray:.3g} ray-triangle tests/s "
        f"({rays * pad:.3g}/s brute-force equivalent); {flops / HOPPER_FP32_FLOPS:.1%} of an "
        f"H100's or H200's FP32 peak at {FLOPS_PER_TEST} flops a triangle test, "
        f"{FLOPS_PER_BOX} a box (kinematics and the rest of a probe not counted)"
    )


def main(args) -> int:
    if args.physics:
        from hgjax import bench_physics

        paths = bench_physics.main(args.trials or (8 if args.quick else 256))
        if args.json:
            Path(args.json).write_text(json.dumps({"physics": paths}, indent=2))
        return 0
    trials_of = study_trials if args.study else concave_cube_trials
    rows = trials_of(args.trials or (64 if args.quick else None))
    ref_rows = spread(rows, 24 if args.quick else 200)
    cores = os.cpu_count() or 1
    what = "the study" if args.study else EXPERIMENT
    print(f"bench: {what}, {len(rows)} trials (CPU references: {len(ref_rows)}), {cores} cores")
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    results = reference_rows(ref_rows, cores) + cpu_rows(ref_rows, rows)
    results += gpu_rows(rows, gpus[0]) if gpus else []
    compare(results)
    print_table(results)
    on_gpu = [r for r in results if r.platform == "gpu"]
    if on_gpu:
        pad = padded(max(len(build_scene(*key).mesh.faces) for key in object_keys(rows)))
        print("\n" + cast_rate(max(on_gpu, key=lambda r: r.trials_per_s), pad))
    if args.scaling and gpus:  # on the concave cube, whose mesh it subdivides
        scaled = scaling(concave_cube_trials(args.trials) if args.study else rows, gpus[0])
    else:
        scaled = None
    if args.json:
        paths = [r.summary() for r in results]
        Path(args.json).write_text(json.dumps({"paths": paths, "scaling": scaled}, indent=2))
    return 0


SCALING_BATCHES = (256, 2800, 16384, 65536)
SCALING_SUBDIVISIONS = (0, 1, 2)
"""Times the concave cube's triangles are each split in four (same surface, 4x as many)."""


def scaling(
    rows: pd.DataFrame,
    device,
    batches=SCALING_BATCHES,
    subdivisions=SCALING_SUBDIVISIONS,
) -> list[dict]:
    """trials/s and peak memory against batch size, and cost per trial against triangles.

    Each batch runs as the runner would run a chunk of that size (`program.default_lanes`).
    The triangle counts are the concave cube subdivided (`trimesh.remesh.subdivide`): the
    same flat faces cut finer, so the trials should end as on the mesh itself (printed).
    """
    out = []
    print(f"\n{'batch':>7} {'lanes':>6} {'trials/s':>10} {'peak MiB':>9} {'compile s':>9}")
    for b in batches:
        reps = rows.iloc[np.arange(b) % len(rows)]
        lanes = program.default_lanes([device], b, program.clustered(device.platform, b))
        t, w, c, m = run_hgjax(reps, [device], batch=b, lanes=lanes)
        print(f"{b:>7} {lanes or '-':>6} {b / w:>10.0f} {m:>9.0f} {c:>9.1f}")
        out.append({"batch": b, "lanes": lanes, "trials_per_s": b / w, "peak_mib": m})
    mesh = build_scene(EXPERIMENT).mesh
    vertices, faces = mesh.vertices, mesh.faces
    cast = program.clustered(device.platform, len(rows))
    lanes, base = program.default_lanes([device], len(rows), cast), None
    print(f"\n{'triangles':>9} {'us/trial':>9} {'peak MiB':>9} {'agree':>7}")
    for k in subdivisions:
        if k:
            vertices, faces = trimesh.remesh.subdivide(vertices, faces)
        t, w, c, m = run_hgjax(rows, [device], lanes=lanes, mesh=(vertices, faces))
        base = t if base is None else base
        agree = float(np.mean(base["outcome"].to_numpy() == t["outcome"].to_numpy()))
        print(f"{len(faces):>9} {w / len(rows) * 1e6:>9.1f} {m:>9.0f} {agree:>7.1%}")
        out.append(
            {
                "triangles": len(faces),
                "us_per_trial": w / len(rows) * 1e6,
                "peak_mib": m,
                "agreement": agree,
            }
        )
    return out
