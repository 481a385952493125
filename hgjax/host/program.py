"""The compiled program of a run: which devices, how wide a batch, one compile.

How a chunk is stepped depends on the device alone (`default_chunk`, `default_lanes`,
`clustered`); `Program` compiles the batched trial once for a chunk's shapes (with the
lane pool, or as one batch) over one device or several, and runs every chunk on it.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hgjax import profile
from hgjax.host import program_cache
from hgjax.trial import pool, rollout
from hgjax.trial.kinematics import make_hand
from hgjax.trial.model import Model
from hgjax.trial.physics import make_physics
from scenes import decompose
from scenes.decompose import Coacd
from scenes.physics import physics_model
from scenes.triangles import padded, stack

DEFAULT_CHUNK = {"cpu": 1024, "gpu": 16384}
"""Trials per chunk and device when neither the sweep nor the command says: on a GPU a
probe of 16,384 trials costs about 3 times one of 2,800 (H100), so bigger is faster."""
POOL_LANES = {
    ("cpu", True): (16, 32, 4),
    ("gpu", False): (512, 4096, 4),
    ("gpu", True): (512, 8192, 2),
}
"""(fewest, most, trials a lane) of the lane pool on a device, by its platform and cast
(`clustered`), when the command does not say: a chunk gets a lane for each `trials a
lane` of its trials on each device, at most the most; with fewer lanes than the fewest
it steps as one batch (so does a pair not listed). Measured (PERFORMANCE.md): on the
2-core CPU 32 lanes ran 144 concave-cube trials 2.0× faster than one batch (the pool
compiles longer there, hence no pool below 16 lanes a device); with one CPU device per
core (`hgjax.host.cores`) 32 lanes a device ran 2,048 trials faster than 16, 48 or 64
(v20), as 32 did on one device for both cores (v17). On an H100 (v26) the study's 14,800
trials: with the brute-force cast 11,511 trials/s on 3,700 lanes, 6,969 on 7,400, 6,483
on 10,000 (its casts fill the card at 3,700), 4,795 as one batch; with the clusters
11,063 on 1,850, 15,729 on 3,700, 18,810 on 7,400, 19,012 on 10,000. (One CPU device for
all 16 cores of the H100's host ran 200 trials 2.2× faster as one batch than on 32
lanes, XLA spreading the batch over the cores: not the commands' default since v20, and
not measured with a device per core.)"""
CLUSTERED_FROM = {"cpu": 0, "gpu": 50_000}
"""The fewest trials of a program for which a device of each platform casts through the
clusters of triangles (`Model.clustered`); below, and on a platform not listed, every ray
tests every triangle. On the CPU the clusters are faster at any size (v5). On an H100
(v26) they ran the study's trials 1.63× faster (18,810 against 11,511 trials/s, each
cast on its own best lanes) but compiled 1.6 s longer (5.5 against 3.9 s): they pay
from about 47,000 trials, so the study (14,800) keeps the brute force."""


def clustered(platform: str, trials: int) -> bool:
    """Whether a program of `trials` trials on a device of `platform` casts through the
    clusters (`CLUSTERED_FROM`)."""
    return platform in CLUSTERED_FROM and trials >= CLUSTERED_FROM[platform]


def make_model(
    devices,
    scenes,
    clusters: bool | None = None,
    controllers=None,
    coacd: Coacd | None = None,
    trials: int = 1,
) -> Model:
    """The model of a program of `trials` trials (by default a few): the hand, the
    scenes' meshes padded to one triangle count and stacked in order, the cast `devices`
    take for so many trials (`clustered`, unless `clusters` says), and the controllers
    (`laws.Controller`s, in order; default the built-ins).

    coacd: None for geometric sensing; else physics sensing of the one scene in
    `scenes`, on its convex pieces cut with these parameters (`scenes.decompose`). One
    object per physics model: MJX collides every fingertip with every listed piece, so
    a stack of objects would multiply each step's cost.
    """
    pad = padded(max(len(s.mesh.faces) for s in scenes))
    objects = stack([s.triangles(pad_to=pad) for s in scenes])
    cast = clustered(devices[0].platform, trials) if clusters is None else clusters
    model = Model(hand=make_hand(), objects=objects, clustered=cast)
    if coacd is not None:
        (scene,) = scenes
        mj_model = physics_model(decompose.pieces(scene.mesh, coacd))
        model = dataclasses.replace(model, sensing="physics", physics=make_physics(mj_model))
    return model if controllers is None else model.with_controllers(controllers)


def pool_bounds(platform: str, clustered: bool) -> tuple[int, int, int]:
    """`POOL_LANES` of a device of `platform` with that cast: (fewest, most, trials a lane)."""
    return POOL_LANES.get((platform, clustered), (0, 0, 1))


def pool_width(platform: str, clustered: bool, chunk: int, devices: int = 1) -> int:
    """Lanes per device that a chunk of `chunk` trials on `devices` devices of `platform`
    with that cast would get from `POOL_LANES`, before the floor below which it steps as
    one batch."""
    _, most, per_lane = pool_bounds(platform, clustered)
    return min(most, chunk // devices // per_lane)


def default_lanes(devices, chunk: int, clustered: bool) -> int | None:
    """Lanes of the lane pool for a chunk of `chunk` trials on `devices` with that cast
    when the command does not say (None: step the chunk as one batch)."""
    platform = devices[0].platform
    per = pool_width(platform, clustered, chunk, len(devices))
    if per < max(pool_bounds(platform, clustered)[0], 1):
        return None
    return per * len(devices)


def default_chunk(devices) -> int:
    return DEFAULT_CHUNK.get(devices[0].platform, DEFAULT_CHUNK["cpu"]) * len(devices)


def chunk_size(devices, wanted: int | None, trials: int) -> int:
    """Trials per chunk: `wanted` (else `default_chunk`), at most the sweep's, rounded up
    to a multiple of the devices."""
    size = min(wanted or default_chunk(devices), trials)
    return -(-size // len(devices)) * len(devices)


enable_compilation_cache = program_cache.enable_compilation_cache


def batch_function(devices: list, lanes: int | None = None):
    """The batched trial over `devices`, and how to place its arguments there.

    It is fn(model, params, inputs, count): `count` (int32) is how many of the chunk's
    trials are real, the rest padding it to the compiled size.
    lanes: None steps every trial of a chunk at once (`rollout.batch`, padding included);
    a number, a lane pool of that many lanes in all (`pool.pool`), shared among the
    devices, which runs no padding.
    One device: plain `jit`. Several: `shard_map` over a `Mesh` of the trial axis, each
    device running its own share (its own while loop) on the replicated model.
    """
    if lanes is None:

        def fn(model, params, inputs, count):
            return rollout.batch(model, params, inputs)
    else:
        width = max(1, lanes // len(devices))

        def fn(model, params, inputs, count):
            return pool.pool(model, params, inputs, width, count=count)

    if len(devices) == 1:
        return jax.jit(fn), lambda *args: args
    mesh = Mesh(np.asarray(devices), ("trials",))
    trials, whole = PartitionSpec("trials"), PartitionSpec()

    def share(model, params, inputs, count):
        """A device's share: its block of the trials, and how many of them are real."""
        size = inputs.step_size.shape[0]
        mine = jnp.clip(count - jax.lax.axis_index("trials") * size, 0, size)
        return fn(model, params, inputs, mine)

    sharded = jax.shard_map(
        share,
        mesh=mesh,
        in_specs=(whole, whole, trials, whole),
        out_specs=trials,
        check_vma=False,
    )
    rep, split = NamedSharding(mesh, whole), NamedSharding(mesh, trials)

    def put(tree, sharding):  # Python's scalars stay scalars, as on one device
        return jax.tree.map(
            lambda x: x if program_cache.scalar(x) else jax.device_put(x, sharding), tree
        )

    def place(model, params, inputs, count):
        return put(model, rep), put(params, rep), put(inputs, split), put(count, rep)

    return jax.jit(sharded), place


class Program:
    """One compiled batched trial for a model and a batch size (compile timed apart).

    lanes: as in `batch_function`; a pool at least as wide as the chunk is one batch.
    disk: keep the program and its executable on disk (`program_cache`), where a later
      process with the same key loads the executable (or, failing that, the program
      untraced, whose compile the compilation cache serves; `cached`: this one did). A
      program the cache cannot key (a user's controller) is traced, lowered and compiled
      every time, as every program is without `disk` (`hgjax bench`, which measures the
      compile).
    compiling: called as XLA's compile starts (or once the kept executable is loaded),
      where this process then waits outside Python: work for threads beside it.
    `key` is its key in the cache (None: not kept). The executable runs over the flat
    leaves of (model, params, inputs, count) and returns the `rollout.Result`'s fields
    as a dict, which needs no serialisation of hgjax's types (`warm.start` loads it
    without importing the trial).
    """

    def __init__(
        self,
        devices,
        model,
        params,
        inputs,
        lanes: int | None = None,
        disk: bool = True,
        compiling=None,
    ):
        t0 = time.perf_counter()
        compiling = compiling or (lambda: None)
        self.size = inputs.step_size.shape[0]
        if lanes is not None and lanes >= self.size:
            lanes = None
        self.lanes = lanes
        fn, self.place = batch_function(devices, lanes)
        args = self.place(model, params, inputs, np.int32(self.size))
        leaves, tree = jax.tree.flatten(args)
        # Over the flat leaves: what jax.export keeps must not hold the model's functions.
        flat = jax.jit(lambda *leaves: fn(*tree.unflatten(leaves))._asdict())
        with profile.part("trace"):  # or find the kept program
            self.key = program_cache.key(devices, lanes, args) if disk else None
        kept = None if self.key is None else program_cache.load_compiled(self.key, leaves)
        self.cached = kept is not None
        if kept is not None:
            self.compiled = kept
            compiling()
        else:
            with profile.part("trace"):
                traced = flat.trace(*leaves)
            if self.key is None:
                with profile.part("lower"):
                    lowered = traced.lower()
                compiling()
                with profile.part("compile"):
                    options = program_cache.compiler_options(devices[0].platform)
                    self.compiled = lowered.compile(options)
            else:
                with profile.part("lower"):  # export reuses the trace above
                    exported = program_cache.save(self.key, jax.export.export(flat)(*leaves))
                self.compiled = program_cache.compile(exported, leaves, self.key, compiling)
        self.compile_s = time.perf_counter() - t0

    @classmethod
    def started(cls, started) -> Program:
        """The program a warm start loaded and compiled (`warm.Started`)."""
        self = cls.__new__(cls)
        self.size = int(started.meta["batch"])
        self.lanes = started.meta["lanes"]
        compiled = started.compiled
        self.place = lambda *args: program_cache.placed(compiled, jax.tree.leaves(args))
        self.key, self.cached = started.program_key, True
        self.compiled, self.compile_s = started.compiled, started.compile_s
        return self

    def __call__(self, model, params, inputs, count: int | None = None) -> rollout.Result:
        """Results of the chunk `inputs`, whose first `count` trials are real (default all).
        `model` may be the model's flat leaves (`warm.Started.model`)."""
        count = np.int32(self.size if count is None else count)
        leaves = jax.tree.leaves(self.place(model, params, inputs, count))
        return result(self.compiled(*leaves))


def result(outputs: dict) -> rollout.Result:
    """The program's outputs (a dict of `rollout.Result`'s fields) as a Result, once ready."""
    return rollout.Result(**jax.block_until_ready(outputs))
