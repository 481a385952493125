"""`hgjax bench`: every CPU path runs the same trials and is compared with the serial
reference; `--scaling` runs the batch sizes as the runner would and finer meshes."""

import argparse
import json

import jax
import numpy as np
import pandas as pd

from hgjax import bench
from hgjax.runner import default_lanes


def test_the_bench_runs_every_cpu_path_on_the_same_trials(tmp_path, capsys):
    out = tmp_path / "bench.json"
    args = argparse.Namespace(quick=False, trials=2, scaling=False, json=str(out))
    assert bench.main(args) == 0
    paths = json.loads(out.read_text())["paths"]
    names = [p["path"] for p in paths]
    assert names[0] == "serial NumPy + MuJoCo C (1 core)"
    assert names[1].startswith("same, multiprocessing")
    assert names[2:4] == ["hgjax, CPU, one batch", "hgjax, CPU, 1-lane pool"]
    serial = paths[0]["trials_per_s"]
    for p in paths:
        assert p["trials"] == 2 and p["trials_per_s"] > 0 and p["probes_per_s"] > 0
        assert np.isclose(p["ratio_to_serial"], p["trials_per_s"] / serial)
        assert p["agreement"] in (0.0, 0.5, 1.0)
        assert (p["compile_s"] is None) == (not p["path"].startswith("hgjax"))
    assert paths[0]["agreement"] == 1.0
    printed = capsys.readouterr().out
    assert all(name in printed for name in names)


def test_scaling_runs_each_batch_as_the_runner_would_and_finer_meshes(monkeypatch, capsys):
    """With the runs faked: the lanes the runner would give each batch, the subdivided
    meshes' triangle counts, and their outcomes' agreement with the mesh's own."""
    calls = []

    def fake_run(rows, device, batch=None, lanes=None, mesh=None):
        faces = None if mesh is None else len(mesh[1])
        calls.append((len(rows), batch, lanes, faces))
        outcome = np.zeros(len(rows), int)
        if faces is not None and faces > 5000:
            outcome[0] = 1  # the finer meshes end one trial differently
        table = pd.DataFrame({"outcome": outcome, "n_probes": 1}, index=rows["trial_id"])
        return table, 0.5, 1.0, 10.0

    monkeypatch.setattr(bench, "run_hgjax", fake_run)
    device = jax.devices("cpu")[0]
    rows = bench.concave_cube_trials(4)
    got = bench.scaling(rows, device, batches=(8, 256), subdivisions=(0, 1, 2))
    assert calls[:2] == [
        (8, 8, default_lanes([device], 8), None),
        (256, 256, default_lanes([device], 256), None),
    ]
    assert [c[3] for c in calls[2:]] == [4248, 4 * 4248, 16 * 4248]
    assert [r["trials_per_s"] for r in got[:2]] == [16.0, 512.0]
    assert [r["agreement"] for r in got[2:]] == [1.0, 0.75, 0.75]
    assert "67968" in capsys.readouterr().out
