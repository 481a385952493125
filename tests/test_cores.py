"""One JAX CPU device per core for the commands (`hgjax.host.cores`), unless the user
chose a count; JAX reads it when it is imported, so a fresh process shows it."""

import os
import subprocess
import sys

import pytest

from hgjax.host import cores
from hgjax.host.program_cache import ROOT

SHOW = (
    "from hgjax.host import cores; cores.every_core(); import jax; print(len(jax.devices('cpu')))"
)


def _cpu_devices(**env) -> int:
    clean = {k: v for k, v in os.environ.items() if k not in (cores.VARIABLE, "XLA_FLAGS")}
    done = subprocess.run(
        [sys.executable, "-c", SHOW],
        capture_output=True,
        text=True,
        env={**clean, "PYTHONPATH": str(ROOT), **env},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.strip())


def test_a_fresh_process_gets_one_cpu_device_per_core():
    assert _cpu_devices() == cores.cores()


@pytest.mark.parametrize(
    "env",
    [{cores.VARIABLE: "3"}, {"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}],
)
def test_a_count_the_user_chose_is_kept(env):
    assert _cpu_devices(**env) == 3


def test_nothing_is_set_once_jax_is_imported(monkeypatch):
    """In a process that imported JAX (a test, a notebook) the variable would come too
    late to count, and would only mislead the processes it starts."""
    monkeypatch.delenv(cores.VARIABLE, raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    import jax  # noqa: F401

    cores.every_core()
    assert cores.VARIABLE not in os.environ


def test_the_commands_take_a_gpus_memory_on_demand_unless_the_user_chose(monkeypatch):
    """`hgjax` sets XLA_PYTHON_CLIENT_PREALLOCATE=false before JAX's backend starts (JAX
    would otherwise take 75% of a GPU at its first transfer); a value the user set stays."""
    from hgjax import cli

    monkeypatch.delenv(cli.PREALLOCATE, raising=False)
    assert cli.main(["cache"]) == 0
    assert os.environ[cli.PREALLOCATE] == "false"
    monkeypatch.setenv(cli.PREALLOCATE, "true")
    assert cli.main(["cache"]) == 0
    assert os.environ[cli.PREALLOCATE] == "true"
