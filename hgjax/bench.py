"""`hgjax bench`: the same trials through every path, side by side, in one invocation.

Paths: (1) the serial reference — NumPy controller + MuJoCo C, one trial after another;
(2) that reference over every CPU core (multiprocessing); (3) hgjax on the CPU, the
trials as one batch and on a lane pool; (4) hgjax on the GPU when there is one, on a lane
pool with each cast (`geometry`: brute force and through the clusters, side by side)
and as one batch. The trials are the study's concave-cube experiment (or a
fixed, evenly spread subset of it); the CPU references run a fixed subset of those
trials, since their cost per trial does not depend on how many run. Every path reports
trials/s and probes/s with compile time apart, peak memory, its ratio to the serial
reference, and how many of the shared trials end with the same outcome.
"""

from __future__ import annotations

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

from hgjax.host.runner import (
    POOL_MIN_CHUNK,
    Program,
    base_params,
    default_lanes,
    padded,
    pool_bounds,
    result_columns,
    trial_inputs,
)
from hgjax.host.sweep import expand, load_sweep
from hgjax.host.workers import one_thread
from hgjax.trial import geometry, kinematics
from hgjax.trial.geometry import stack
from scenes.scene import build_scene

PAPER = Path(__file__).resolve().parent.parent / "sweeps" / "paper.toml"
RAYS_PER_PROBE = 12
"""Rays cast per probe: translate, approach and wrap, plus three links, for each finger."""
FLOPS_PER_TEST = 40
"""Floating-point operations of one ray–triangle test (two crosses, three dots, compares)."""
FLOPS_PER_BOX = 16
"""Of one ray–box slab test (three axes: two products, min/max), with its share of the
repeated min that picks the nearest boxes."""
H100_FP32_FLOPS = 67e12
"""NVIDIA H100 SXM peak non-tensor FP32 rate (vendor datasheet)."""


def concave_cube_trials(n: int | None) -> pd.DataFrame:
    trials = expand(load_sweep(PAPER))
    trials = trials[trials["experiment"] == "concave_cube"].reset_index(drop=True)
    if n is not None and n < len(trials):
        trials = trials.iloc[np.linspace(0, len(trials) - 1, n).round().astype(int)]
    return trials.reset_index(drop=True)


_WORKER = {}


def _serial_init():
    """Build the scene once per worker process, outside the timed part."""
    from hgjax.reference import serial

    scene = build_scene("concave_cube")
    _WORKER.update(
        scene=scene, hand=serial.SerialHand(scene), params=base_params(load_sweep(PAPER))
    )


def _worker_init():
    jax.config.update("jax_platforms", "cpu")  # a worker process never touches the GPU
    one_thread()  # a core each, as a careful researcher would run them
    _serial_init()


def _serial_worker(rows: list[dict]) -> list[tuple[int, str, int]]:
    from hgjax.reference import serial

    if not _WORKER:
        _serial_init()
    out = []
    for r in rows:
        quat = [r["quat_w"], r["quat_x"], r["quat_y"], r["quat_z"]]
        res = serial.simulate(
            _WORKER["scene"],
            quat,
            [r["pos_x"], r["pos_y"], r["pos_z"]],
            r["step_size_mm"] / 1000,
            r["controller"] == "switching",
            r["seed"],
            _WORKER["params"],
            _WORKER["hand"],
        )
        out.append((r["trial_id"], res.outcome, res.n_probes))
    return out


def run_serial(rows: pd.DataFrame, workers: int):
    """Outcomes, wall time and peak memory (MiB) of the reference on `workers` processes,
    one BLAS thread each (`workers.ONE_THREAD`); the serial reference is one such process.

    Worker start-up (imports, building the scene) is left out of the time: what is
    measured is the trials, as a researcher's long run would see them.
    """
    records = rows.to_dict("records")
    parts = [records[i::workers] for i in range(workers)]
    with mp.get_context("spawn").Pool(workers, initializer=_worker_init) as pool:
        pool.map(_serial_worker, [[] for _ in range(workers)])  # wait for every worker
        t0 = time.perf_counter()
        out = [x for part in pool.map(_serial_worker, parts) for x in part]
        wall = time.perf_counter() - t0
    table = pd.DataFrame(out, columns=["trial_id", "outcome", "n_probes"]).set_index("trial_id")
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 * workers
    return table, wall, rss


CAST_PLATFORMS = {"cpu": "cpu", "gpu": "cuda"}
"""`lax.platform_dependent`'s name (`geometry.CLUSTERED_PLATFORMS`) for a device's
platform. hgjax's GPU path has been measured on NVIDIA cards only."""


def _cast_platform(device) -> str:
    return CAST_PLATFORMS.get(device.platform, device.platform)


def clustered(device) -> bool:
    """Whether casts on `device` take the clusters by default (else the brute force)."""
    return _cast_platform(device) in geometry.CLUSTERED_PLATFORMS


def cluster_platforms(device, clusters: bool | None) -> tuple[str, ...]:
    """`geometry.CLUSTERED_PLATFORMS` with `device`'s platform added (True), taken out
    (False) or left as it is (None)."""
    on = set(geometry.CLUSTERED_PLATFORMS)
    if clusters is not None:
        name = _cast_platform(device)
        on = on | {name} if clusters else on - {name}
    return tuple(sorted(on))


def run_hgjax(rows, device, batch: int | None = None, lanes=None, mesh=None, clusters=None):
    """Outcomes, wall time after compile, compile time and peak device memory (MiB).

    lanes: the lane pool's width (`runner.Program`); None steps each batch whole.
    mesh: (vertices, faces) in place of the concave cube's own.
    clusters: True or False casts through the clusters or by brute force on `device`;
      None, its default (`clustered`).
    """
    params = base_params(load_sweep(PAPER))
    scene = build_scene("concave_cube")
    vertices, faces = mesh or (scene.mesh.vertices, scene.mesh.faces)
    with jax.default_device(device), geometry.clustered_on(cluster_platforms(device, clusters)):
        hand = kinematics.make_hand()
        objects = stack([geometry.triangles_from_mesh(vertices, faces, padded(len(faces)))])
        size = batch or len(rows)
        chunks = [rows.iloc[i : i + size] for i in range(0, len(rows), size)]
        inputs = [trial_inputs(c, size) for c in chunks]
        program = Program([device], hand, objects, inputs[0], params, lanes)
        program(hand, objects, inputs[0], params)  # warm: first call moves the constants
        t0 = time.perf_counter()
        cols = [
            result_columns(program(hand, objects, i, params, len(c)), len(c))
            for c, i in zip(chunks, inputs, strict=True)
        ]
        wall = time.perf_counter() - t0
    table = pd.DataFrame({k: np.concatenate([c[k] for c in cols]) for k in ("outcome", "n_probes")})
    table.index = rows["trial_id"].to_numpy()
    stats = device.memory_stats() or {}
    peak = (
        stats.get("peak_bytes_in_use", 0) / 2**20
        or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    )
    return table, wall, program.compile_s, peak


CAST_NAMES = {True: "clustered cast", False: "brute-force cast"}


def _pool_lanes(device, n: int) -> int:
    """The pool width the runner gives `n` trials on `device` (`runner.POOL_LANES`), also
    where the runner would step so few as one batch: the bench shows the pool anyway."""
    return max(1, min(pool_bounds(device.platform)[1], n // POOL_MIN_CHUNK))


def main(args) -> int:
    quick = args.quick
    n_all = args.trials or (64 if quick else 2800)
    n_ref = min(n_all, 24 if quick else 200)
    rows = concave_cube_trials(n_all)
    ref_rows = rows.iloc[np.linspace(0, len(rows) - 1, n_ref).round().astype(int)]
    cores = os.cpu_count() or 1
    results = []

    def add(name, table, wall, compile_s, mem, n, cast=None):
        probes = int(table["n_probes"].sum())
        results.append(
            {
                "path": name,
                "cast": cast,
                "trials": n,
                "wall_s": wall,
                "compile_s": compile_s,
                "trials_per_s": n / wall,
                "probes_per_s": probes / wall,
                "peak_mib": mem,
                "table": table,
            }
        )

    print(
        f"bench: concave_cube, {len(rows)} trials (CPU references: {len(ref_rows)}), {cores} cores"
    )
    t, w, m = run_serial(ref_rows, 1)
    add("serial NumPy + MuJoCo C (1 core)", t, w, None, m, len(ref_rows))
    t, w, m = run_serial(ref_rows, cores)
    add(f"same, multiprocessing ({cores} cores)", t, w, None, m, len(ref_rows))
    cpu = jax.devices("cpu")[0]
    cast = CAST_NAMES[clustered(cpu)]
    t, w, c, m = run_hgjax(ref_rows, cpu)
    add("hgjax, CPU, one batch", t, w, c, m, len(ref_rows), cast)
    lanes = _pool_lanes(cpu, len(ref_rows))
    t, w, c, m = run_hgjax(ref_rows, cpu, lanes=lanes)
    add(f"hgjax, CPU, {lanes}-lane pool", t, w, c, m, len(ref_rows), cast)
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    if gpus:
        gpu, lanes = gpus[0], _pool_lanes(gpus[0], len(rows))
        default = clustered(gpu)
        # The pool with each cast, side by side: the default first.
        for clusters in (default, not default):
            t, w, c, m = run_hgjax(rows, gpu, lanes=lanes, clusters=clusters)
            cast = CAST_NAMES[clusters]
            add(f"hgjax, GPU, {lanes}-lane pool, {cast}", t, w, c, m, len(rows), cast)
        t, w, c, m = run_hgjax(rows, gpu)
        add(f"hgjax, GPU ({gpu.device_kind})", t, w, c, m, len(rows), CAST_NAMES[default])

    serial_rate = results[0]["trials_per_s"]
    ref = results[0]["table"]
    print(
        f"\n{'path':<44} {'trials':>6} {'trials/s':>10} {'probes/s':>11} {'compile s':>9} "
        f"{'peak MiB':>9} {'x serial':>9} {'x cores':>8} {'agree':>7}"
    )
    cores_rate = results[1]["trials_per_s"]
    for r in results:
        shared = ref.index.intersection(r["table"].index)
        agree = float(np.mean(ref.loc[shared, "outcome"] == r["table"].loc[shared, "outcome"]))
        r["agreement"] = agree
        r["ratio_to_serial"] = r["trials_per_s"] / serial_rate
        r["ratio_to_all_cores"] = r["trials_per_s"] / cores_rate
        comp = "-" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
        print(
            f"{r['path']:<44} {r['trials']:>6} {r['trials_per_s']:>10.1f} "
            f"{r['probes_per_s']:>11.0f} {comp:>9} {r['peak_mib']:>9.0f} "
            f"{r['ratio_to_serial']:>9.1f} {r['ratio_to_all_cores']:>8.1f} {agree:>7.1%}"
        )
    if gpus:
        g = max(results[-3:], key=lambda r: r["trials_per_s"])  # the fastest GPU row
        pad = padded(len(build_scene("concave_cube").mesh.faces))
        rays = g["probes_per_s"] * RAYS_PER_PROBE
        if g["cast"] == CAST_NAMES[True]:
            boxes = pad // geometry.CLUSTER
            per_ray = geometry.NEAREST_CLUSTERS * geometry.CLUSTER
            how = f"{boxes} cluster boxes and {per_ray} of the {pad} triangles"
        else:
            boxes, per_ray = 0, pad
            how = f"all {pad} triangles (brute force)"
        flops = rays * (per_ray * FLOPS_PER_TEST + boxes * FLOPS_PER_BOX)
        print(
            f"\nGPU ({g['path']}): {rays:.3g} rays/s ({RAYS_PER_PROBE} a probe), each tested "
            f"against {how}: {rays * per_ray:.3g} ray-triangle tests/s "
            f"({rays * pad:.3g}/s brute-force equivalent); {flops / H100_FP32_FLOPS:.1%} of the "
            f"H100's FP32 peak at {FLOPS_PER_TEST} flops a triangle test, {FLOPS_PER_BOX} a box "
            "(kinematics and the rest of a probe not counted)"
        )
    scaled = scaling(rows, gpus[0]) if args.scaling and gpus else None
    if args.json:
        paths = [{k: v for k, v in r.items() if k != "table"} for r in results]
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

    Each batch runs as the runner would run a chunk of that size (`runner.default_lanes`).
    The triangle counts are the concave cube subdivided (`trimesh.remesh.subdivide`): the
    same flat faces cut finer, so the trials should end as on the mesh itself (printed).
    """
    out = []
    print(f"\n{'batch':>7} {'lanes':>6} {'trials/s':>10} {'peak MiB':>9} {'compile s':>9}")
    for b in batches:
        reps = rows.iloc[np.arange(b) % len(rows)]
        lanes = default_lanes([device], b)
        t, w, c, m = run_hgjax(reps, device, batch=b, lanes=lanes)
        print(f"{b:>7} {lanes or '-':>6} {b / w:>10.0f} {m:>9.0f} {c:>9.1f}")
        out.append({"batch": b, "lanes": lanes, "trials_per_s": b / w, "peak_mib": m})
    mesh = build_scene("concave_cube").mesh
    vertices, faces = mesh.vertices, mesh.faces
    lanes, base = default_lanes([device], len(rows)), None
    print(f"\n{'triangles':>9} {'us/trial':>9} {'peak MiB':>9} {'agree':>7}")
    for k in subdivisions:
        if k:
            vertices, faces = trimesh.remesh.subdivide(vertices, faces)
        t, w, c, m = run_hgjax(rows, device, lanes=lanes, mesh=(vertices, faces))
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
