"""`hgjax run` started warm: a rerun of a sweep whose start was kept (`hgjax.host.warm`)
dispatches its first chunk from the kept arguments, builds neither meshes nor model, runs
its other chunks on them, and writes the very bytes of the cold run; `--profile` is on
stderr, with the parts that came before the first trial."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import pandas as pd
import pytest

from hgjax.host import cores, program_cache, warm
from hgjax.host.runner import run_sweep
from hgjax.host.sweep import parse_sweep

SWEEP = """
name = "warm"
seed = 3
[defaults]
trials = 2
controllers = ["convex", "switching"]
step_sizes_mm = [4]
[[experiment]]
id = "sphere"
objects = ["sphere"]
orientations_deg = []
"""
ROW = re.compile(r"^\s*(?P<name>\S.*?)\s+(?P<all>[\d.]+) s(?:\s+(?P<before>[\d.]+) s)?$")


def _run(sweep: Path, out: Path, cache: Path, devices: int = 1) -> tuple[dict, str]:
    """`hgjax run --profile` in a fresh process on `devices` CPU devices (default one,
    as this process has), chunks of 2 (two chunks): its parts (name -> (all, before the
    first trial)) from stderr, and its stdout."""
    cmd = [sys.executable, "-m", "hgjax.cli", "run", str(sweep), "--out", str(out)]
    flags = ["--chunk-size", "2", "--no-report", "--no-progress", "--profile"]
    env = {**os.environ, "HGJAX_CACHE": str(cache), "PYTHONPATH": str(program_cache.ROOT)}
    env[cores.VARIABLE] = str(devices)
    done = subprocess.run(
        [*cmd, *flags], capture_output=True, text=True, env=env, cwd=program_cache.ROOT, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    parts = {}
    for line in done.stderr.splitlines():
        if m := ROW.match(line):
            parts[m["name"]] = (float(m["all"]), m["before"] and float(m["before"]))
    return parts, done.stdout


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    root = tmp_path_factory.mktemp("warm")
    sweep = root / "warm.toml"
    sweep.write_text(SWEEP)
    parts, _ = _run(sweep, root / "cold", root / "cache")
    return root, sweep, parts


def test_a_warm_rerun_starts_from_the_kept_arguments_and_writes_the_same_bytes(cold):
    root, sweep, cold_parts = cold
    assert "mesh build" in cold_parts and "arguments" in cold_parts  # looked, found none
    assert len(list((root / "cache/starts").glob("*.npz"))) == 1
    parts, stdout = _run(sweep, root / "again", root / "cache")
    assert "mesh build" not in parts and "model" not in parts, parts
    assert parts["sweep"][1] == 0.0  # expanded after the first chunk's dispatch
    assert "trace" not in parts and "lower" not in parts, parts  # the executable kept
    assert parts["compile"][1] == parts["compile"][0]  # loaded before the first trial
    assert "first trial at" not in stdout and "wrote" in stdout  # the profile is on stderr
    info = json.loads((root / "again/run.json").read_text())
    assert info["program_cached"] is True and info["trials"] == 4
    assert (
        info["triangles_padded"]
        == json.loads((root / "cold/run.json").read_text())["triangles_padded"]
    )
    cold_table = (root / "cold/trials.parquet").read_bytes()
    assert (root / "again/trials.parquet").read_bytes() == cold_table
    assert len(list((root / "again/chunks").glob("*.parquet"))) == 2


def test_on_two_devices_a_warm_rerun_writes_the_bytes_of_one(cold):
    """A run sharded over two CPU devices (one per core, `hgjax run`'s default on this
    machine) keeps its start too; its warm rerun places the kept arguments as the
    program reads them (replicated, or split over the trials) and writes the same bytes
    as one device's run."""
    root, sweep, _ = cold
    _run(sweep, root / "two", root / "cache-two", devices=2)
    parts, _ = _run(sweep, root / "two-again", root / "cache-two", devices=2)
    assert "mesh build" not in parts and "trace" not in parts, parts  # the warm start
    assert json.loads((root / "two-again/run.json").read_text())["devices"] == 2
    one = (root / "cold/trials.parquet").read_bytes()
    assert (root / "two/trials.parquet").read_bytes() == one
    assert (root / "two-again/trials.parquet").read_bytes() == one
    # Without the kept executable the kept program's call is lowered over arguments on
    # the devices' mesh, which only the long way places: it goes that way (its compile
    # served by XLA's cache) and writes the same bytes.
    shutil.rmtree(root / "cache-two/executables")
    parts, _ = _run(sweep, root / "two-third", root / "cache-two", devices=2)
    assert "mesh build" in parts and "lower" in parts, parts
    assert (root / "two-third/trials.parquet").read_bytes() == one


def test_another_sweep_text_starts_the_long_way(cold):
    root, sweep, _ = cold
    other = root / "other.toml"
    other.write_text(SWEEP.replace("seed = 3", "seed = 4"))
    parts, _ = _run(other, root / "other", root / "cache")
    assert "mesh build" in parts  # no kept start of this text: built as cold
    a = pd.read_parquet(root / "cold/trials.parquet")
    b = pd.read_parquet(root / "other/trials.parquet")
    assert (a["quat_y"] != b["quat_y"]).all() and (a["seed"] != b["seed"]).all()  # its own


def test_a_start_from_another_text_is_not_taken(cold, tmp_path, monkeypatch):
    """The file read for the warm start and the sweep the run loads differ (edited in
    between): the run drops the dispatched chunk and runs that sweep the long way."""
    root, sweep, _ = cold
    monkeypatch.setenv("HGJAX_CACHE", str(root / "cache"))
    other = parse_sweep(SWEEP.replace("seed = 3", "seed = 5"), "other.toml")
    options = {"chunk_size": 2, "progress": False, "report": False}
    with jax.enable_x64(False):
        started = warm.start(sweep, 2, None, tmp_path / "started")
        assert started is not None  # the cold run's kept start, found in this process
        a = run_sweep(other, tmp_path / "started", started=started, **options)
        b = run_sweep(other, tmp_path / "long", **options)
    assert (a / "trials.parquet").read_bytes() == (b / "trials.parquet").read_bytes()
    cold_table = pd.read_parquet(root / "cold/trials.parquet")
    assert (pd.read_parquet(a / "trials.parquet")["seed"] != cold_table["seed"]).all()
