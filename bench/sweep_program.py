"""A sweep's geometric trials as `hgjax run` builds them, for the scripts that measure them.

`build` makes the model the runner makes (`hgjax.host.runner.run_sweep`: the sweep's
objects in one stack, its controllers' laws) and keeps what cutting chunks and their
inputs takes; `first_chunk` adds the runner's program for the first chunk on these
devices, placed and ready to trace. The scripts that compare revisions import hgjax from
another tree (`git archive REV`), so only steps every revision since v20 has are used.
"""

from __future__ import annotations

from typing import Any, NamedTuple


class Built(NamedTuple):
    sweep: Any  # hgjax.host.sweep.Sweep
    trials: Any  # the trials measured (pandas.DataFrame), in expansion order
    keys: list  # the model's stack of objects, in order (`columns.object_keys`)
    names: list  # the controllers' names (`columns.controller_names`)
    model: Any  # hgjax.trial.model.Model

    def chunks(self, size: int) -> list:
        """The runner's chunks of at most `size` trials: [(rows, params)]."""
        from hgjax.host import runner

        return runner.cut_chunks(self.sweep, self.trials, size)

    def inputs(self, rows, size: int):
        """The `TrialInputs` of `rows`, padded to `size`."""
        from hgjax.host import columns

        return columns.trial_inputs(rows, size, self.keys, controllers=self.names)


def build(sweep, trials=None, devices=None, timed=None) -> Built:
    """The model of `trials` (default: all of `sweep`'s) on `devices` (default: JAX's
    local devices). `timed(label, fn)`, if given, runs the mesh build and the model's
    build (labels "mesh build", "model") and may time them."""
    import jax

    from hgjax.host import checks, columns, program, runner

    run = timed or (lambda _label, fn: fn())
    trials = checks.trials_of(sweep) if trials is None else trials
    scenes = run("mesh build", lambda: checks.scenes_of(sweep, trials))
    devices = jax.local_devices() if devices is None else devices
    keys, names = columns.object_keys(trials), columns.controller_names(trials)
    laws = runner.laws_of(sweep, names)
    model = run(
        "model",
        lambda: program.make_model(
            devices, [scenes[k] for k in keys], controllers=laws, trials=len(trials)
        ),
    )
    return Built(sweep, trials, keys, names, model)


class FirstChunk(NamedTuple):
    fn: Any  # the jitted program (`program.batch_function`)
    args: tuple  # its arguments, placed on the devices
    size: int  # the chunk's padded size
    lanes: int | None  # the lane pool's lanes, None for one batch


def first_chunk(built: Built, devices=None) -> FirstChunk:
    """The runner's program for `built`'s first chunk: its chunk size and lane pool on
    `devices` (as `program.Program` picks them), and its placed arguments."""
    import jax
    import jax.numpy as jnp

    from hgjax.host import program

    devices = jax.local_devices() if devices is None else devices
    size = program.chunk_size(devices, built.sweep.chunk_size, len(built.trials))
    rows, params = built.chunks(size)[0]
    lanes = program.default_lanes(devices, size, built.model.clustered)
    if lanes is not None and lanes >= size:  # a pool as wide as the chunk is one batch
        lanes = None
    fn, place = program.batch_function(devices, lanes)
    args = place(built.model, params, built.inputs(rows, size), jnp.int32(size))
    return FirstChunk(fn, args, size, lanes)
