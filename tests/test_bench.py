"""`hgjax bench`: every CPU path runs the same trials and is compared with the serial
reference; `--scaling` runs the batch sizes as the runner would and finer meshes."""

import argparse
import json

import jax
import numpy as np
import pandas as pd

from hgjax import bench
from hgjax.host import program
from hgjax.host.program import default_lanes
from hgjax.trial import rollout


def test_the_bench_runs_every_cpu_path_on_the_same_trials(tmp_path, capsys):
    """Three real trials through every CPU path: each row runs them all and says so; the
    references have no compile; the serial code on every core is the serial code, and
    hgjax's two CPU programs (one batch, the lane pool of `rollout.WIDTH` lanes) end
    each trial alike."""
    out = tmp_path / "bench.json"
    args = argparse.Namespace(
        quick=False, trials=3, scaling=False, json=str(out), physics=False, study=False
    )
    assert bench.main(args) == 0
    paths = json.loads(out.read_text())["paths"]
    names = [p["path"] for p in paths]
    assert names[0] == "serial NumPy + MuJoCo C (1 core)"
    assert names[1].startswith("same, multiprocessing")
    pool = f"hgjax, CPU (1 device), {rollout.WIDTH}-lane pool"
    assert names[2:4] == ["hgjax, CPU (1 device), one batch", pool]
    for p in paths:
        assert p["trials"] == 3 and p["trials_per_s"] > 0 and p["probes_per_s"] > 0
        assert (p["compile_s"] is None) == (p["platform"] is None)
    assert [p["agreement"] for p in paths[:2]] == [1.0, 1.0]
    assert paths[2]["agreement"] == paths[3]["agreement"]
    assert paths[2]["cast"] == paths[3]["cast"] == bench.CAST_NAMES[True]  # the CPU's
    printed = capsys.readouterr().out
    assert all(name in printed for name in names)


def test_the_study_bench_runs_each_trial_on_its_own_object_and_parameters():
    """`--study`'s trials spread over the six experiments: hgjax's program of all their
    objects (the runner's) ends each as the serial reference does on that trial's own
    scene and parameters, in outcome and probe count (the study agrees on 97% of its
    trials, so one of six may differ; a wrong object or parameter set moves most)."""
    rows = bench.study_trials(6)
    assert len(bench.object_keys(rows)) >= 5 and rows["experiment"].nunique() >= 5
    serial, *_ = bench.run_serial(rows, 1)
    hgjax, *_ = bench.run_hgjax(rows, jax.devices("cpu")[:1])
    assert list(hgjax.index) == list(serial.index) == list(rows["trial_id"])
    same = (hgjax["outcome"] == serial["outcome"]) & (hgjax["n_probes"] == serial["n_probes"])
    assert same.sum() >= 5, pd.concat([serial, hgjax], axis=1)


def test_the_cpu_pool_also_runs_every_trial_where_the_references_run_a_subset(monkeypatch):
    """Beside the references' subset, the CPU lane pool runs every trial of the bench (as
    a run's chunks of thousands do), at the width the runner's policy gives that many;
    with no more trials than the subset, no such row."""
    calls = []

    def run(rows, devices, lanes=None, **_):
        calls.append((len(rows), lanes))
        table = pd.DataFrame({"outcome": "done", "n_probes": 1}, index=rows["trial_id"])
        return table, 1.0, 1.0, 1.0

    monkeypatch.setattr(bench, "run_hgjax", run)
    rows = pd.DataFrame({"trial_id": np.arange(600)})
    cpus = jax.devices("cpu")
    names = [r.path for r in bench.cpu_rows(rows[:20], rows)]
    wide = bench.pool_lanes(cpus, 600, True)
    assert names[2] == f"hgjax, CPU (1 device), {wide}-lane pool, all trials"
    assert calls == [(20, None), (20, bench.pool_lanes(cpus, 20, True)), (600, wide)]
    calls.clear()
    assert len(bench.cpu_rows(rows[:20], rows[:20])) == 2 and len(calls) == 2


def _row(path, outcomes, wall_s, platform=None):
    table = pd.DataFrame({"outcome": outcomes, "n_probes": 10}, index=range(len(outcomes)))
    return bench.Row(path, platform, table, wall_s, None if platform is None else 1.0, 1.0)


def test_each_row_is_compared_with_the_serial_reference_on_the_trials_they_share():
    """Rates from the trials and the wall time, ratios to the serial row (the first) and
    to the all-cores row (the second), agreement on the shared trial ids only."""
    serial = _row("serial", ["done", "done", "lost_contact", "done"], 4.0)  # 1 trial/s
    cores = _row("cores", ["done", "done", "lost_contact", "done"], 1.0)  # 4 trials/s
    gpu = _row("gpu", ["done", "timeout_cycling"], 0.25, "gpu")  # 8 trials/s, ids 0-1
    gpu.table.index = [1, 2]  # shares trials 1 (done: agrees) and 2 (lost: does not)
    bench.compare([serial, cores, gpu])
    assert (serial.trials_per_s, cores.trials_per_s, gpu.trials_per_s) == (1.0, 4.0, 8.0)
    assert gpu.probes_per_s == 80.0
    assert (gpu.ratio_to_serial, gpu.ratio_to_all_cores) == (8.0, 2.0)
    assert (cores.ratio_to_serial, cores.ratio_to_all_cores) == (4.0, 1.0)
    assert (serial.agreement, cores.agreement, gpu.agreement) == (1.0, 1.0, 0.5)
    summary = gpu.summary()
    assert "table" not in summary and summary["trials"] == 2 and summary["platform"] == "gpu"


def test_scaling_runs_each_batch_as_the_runner_would_and_finer_meshes(monkeypatch, capsys):
    """With the runs faked: the lanes the runner would give each batch, the subdivided
    meshes' triangle counts, and their outcomes' agreement with the mesh's own."""
    calls = []
    own = len(bench.build_scene("concave_cube").mesh.faces)

    def fake_run(rows, devices, batch=None, lanes=None, mesh=None):
        faces = None if mesh is None else len(mesh[1])
        calls.append((len(rows), batch, lanes, faces))
        outcome = np.zeros(len(rows), int)
        if faces is not None and faces > own:
            outcome[0] = 1  # the finer meshes end one trial differently
        table = pd.DataFrame({"outcome": outcome, "n_probes": 1}, index=rows["trial_id"])
        return table, 0.5, 1.0, 10.0

    monkeypatch.setattr(bench, "run_hgjax", fake_run)
    device = jax.devices("cpu")[0]
    rows = bench.concave_cube_trials(4)
    got = bench.scaling(rows, device, batches=(8, 256), subdivisions=(0, 1, 2))
    assert calls[:2] == [
        (8, 8, default_lanes([device], 8, True), None),
        (256, 256, default_lanes([device], 256, True), None),
    ]
    assert [c[3] for c in calls[2:]] == [own, 4 * own, 16 * own]
    assert [r["trials_per_s"] for r in got[:2]] == [16.0, 512.0]
    assert [r["agreement"] for r in got[2:]] == [1.0, 0.75, 0.75]
    assert str(16 * own) in capsys.readouterr().out


class _FakeGPU:
    platform = "gpu"
    device_kind = "Fake GPU"


def test_the_gpu_rows_run_the_pool_with_each_cast_side_by_side(monkeypatch, capsys):
    """With hgjax's runs faked and a fake GPU listed: the pool runs with the GPU's
    default cast and with the other one, then one batch with the default; the
    rays-per-second line describes the fastest GPU row's cast, picked by platform."""
    calls = []
    gpu, cpu = _FakeGPU(), jax.devices("cpu")[0]
    default = program.clustered(gpu.platform, 4)

    def fake_run(rows, devices, batch=None, lanes=None, mesh=None, clusters=None):
        (device,) = devices
        calls.append((device.platform, lanes, clusters))
        table = pd.DataFrame({"outcome": "done", "n_probes": 10}, index=rows["trial_id"])
        fast = device.platform == "gpu" and clusters is (not default)
        return table, 0.1 if fast else 1.0, 2.0, 100.0

    monkeypatch.setattr(bench, "run_hgjax", fake_run)
    listed = {"cpu": [cpu], None: [cpu, gpu]}
    monkeypatch.setattr(bench.jax, "devices", lambda kind=None: listed[kind])
    args = argparse.Namespace(
        quick=False, trials=4, scaling=False, json=None, physics=False, study=False
    )
    assert bench.main(args) == 0
    lanes = bench.pool_lanes([gpu], 4, default)
    assert lanes == rollout.WIDTH  # 4 trials: the narrowest pool, where the runner steps a batch
    assert bench.pool_lanes([gpu], 4, not default) == lanes
    assert calls[2:] == [("gpu", lanes, default), ("gpu", lanes, not default), ("gpu", None, None)]
    out = capsys.readouterr().out
    other = bench.CAST_NAMES[not default]
    assert f"hgjax, GPU, {lanes}-lane pool, {bench.CAST_NAMES[default]}" in out
    assert f"GPU (hgjax, GPU, {lanes}-lane pool, {other})" in out
    analysis = out.split("rays/s")[1]
    assert ("cluster boxes" in analysis) == (not default)  # the fast row is the other cast


def test_casts_go_through_the_clusters_where_they_pay():
    """The measured default: the CPU's casts through the clusters at any size, a GPU's
    from `CLUSTERED_FROM` trials of a program (below, their longer compile costs more
    than they save), another platform's by brute force."""
    assert program.clustered("cpu", 1) and program.clustered("cpu", 10**6)
    many = program.CLUSTERED_FROM["gpu"]
    assert not program.clustered("gpu", many - 1) and program.clustered("gpu", many)
    assert not program.clustered("gpu", 14800)  # the study: the brute force
    assert not program.clustered("tpu", 10**6)
