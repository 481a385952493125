"""One JAX CPU device per core, for the commands that run trials.

XLA:CPU runs one program's small operations on about one thread: on one CPU device the
study's lane pool left much of the second of two cores idle (PERFORMANCE.md, v20).
Given one device per core, the runner's `shard_map` (`program.batch_function`) steps a
share of each chunk on every core, each device its own while loop and lane pool
(`program.POOL_LANES`, per device); every trial ends as on one device, to the bit.

JAX takes its CPU device count once, when its backend starts: `every_core` must run
before anything uses JAX. A count the user chose (`JAX_NUM_CPU_DEVICES`, or
`--xla_force_host_platform_device_count` in `XLA_FLAGS`) is left as it is. Only the
CPU's devices are set: on a machine with a GPU, JAX's default devices stay the GPUs.
"""

from __future__ import annotations

import os
import sys

FLAG = "--xla_force_host_platform_device_count"
VARIABLE = "JAX_NUM_CPU_DEVICES"


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def chosen() -> bool:
    """Whether the user set the CPU device count, or JAX is already imported (it read the
    count then: setting it now would only mislead the processes this one starts)."""
    return VARIABLE in os.environ or FLAG in os.environ.get("XLA_FLAGS", "") or "jax" in sys.modules


def every_core() -> None:
    """One CPU device per core from here on, unless the count is chosen (`chosen`)."""
    if not chosen():
        os.environ[VARIABLE] = str(cores())
