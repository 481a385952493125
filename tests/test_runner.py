"""Running sweeps: chunking changes nothing, a killed run resumes to the same table,
a run directory refuses another sweep, the report is built from a real run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import pandas as pd
import pytest

from hgjax.analysis import stats
from hgjax.analysis.report import write_report
from hgjax.errors import UserError
from hgjax.files import cache_dir
from hgjax.host import program_cache
from hgjax.host.program import default_lanes
from hgjax.host.runner import run_sweep
from hgjax.host.sweep import parse_sweep
from hgjax.names import OUTCOMES


def _sphere_and_concave_cube(name: str, seed: int, trials: int, steps: str, angles: str) -> str:
    """A sweep of both controllers on the sphere and on the concave cube at `angles`."""
    return f"""
name = "{name}"
seed = {seed}
[defaults]
trials = {trials}
controllers = ["convex", "switching"]
step_sizes_mm = {steps}
[[experiment]]
id = "sphere"
objects = ["sphere"]
orientations_deg = []
[[experiment]]
id = "concave_cube"
objects = ["concave_cube"]
orientations_deg = {angles}
"""


TINY = _sphere_and_concave_cube("tiny", seed=7, trials=2, steps="[3, 6]", angles="[15]")

pytestmark = pytest.mark.usefixtures("float32_and_cache")  # conftest.py


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sweep = parse_sweep(TINY, "tiny.toml")
    root = tmp_path_factory.mktemp("runs")
    a = run_sweep(sweep, root / "chunk3", chunk_size=3, progress=False, report=False)
    b = run_sweep(sweep, root / "chunk8", chunk_size=8, progress=False, report=False)
    return sweep, a, b


def test_a_lane_pool_changes_no_outcome(runs, tmp_path):
    """Chunks of 6 (the last padded: 4 trials) stepped on 3 lanes end as chunks of 8
    stepped whole: the same outcome, probes and recoveries; values equal to float32
    rounding (two programs may round the same sum differently in the last bit)."""
    sweep, _, b = runs
    pooled = run_sweep(
        sweep, tmp_path / "lanes3", chunk_size=6, lanes=3, progress=False, report=False
    )
    assert json.loads((pooled / "run.json").read_text())["lanes"] == 3
    tp, tb = pd.read_parquet(pooled / "trials.parquet"), pd.read_parquet(b / "trials.parquet")
    exact = tb.select_dtypes(exclude="float").columns
    pd.testing.assert_frame_equal(tp[exact], tb[exact])
    pd.testing.assert_frame_equal(tp, tb, check_exact=False, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "platform, clustered, devices, chunk, lanes",
    [
        ("cpu", True, 1, 60, None),  # fewer than 16 lanes' worth: one batch
        ("cpu", True, 1, 100, 25),
        ("cpu", True, 1, 1024, 32),  # at most 32 a device
        ("cpu", True, 2, 100, None),  # 12 a device
        ("cpu", True, 2, 144, 36),  # the quick sweep on two cores: 18 each
        ("cpu", True, 2, 2048, 64),
        ("cpu", True, 16, 16384, 512),
        ("cpu", False, 1, 1024, None),  # not measured: one batch
        ("gpu", False, 1, 1000, None),  # brute force: a lane for every 4 trials
        ("gpu", False, 1, 2800, 700),
        ("gpu", False, 1, 14800, 3700),  # the study
        ("gpu", False, 1, 16384, 4096),
        ("gpu", False, 1, 65536, 4096),
        ("gpu", False, 2, 32768, 8192),
        ("gpu", True, 1, 1000, None),  # the clusters: a lane for every 2 trials
        ("gpu", True, 1, 14800, 7400),
        ("gpu", True, 1, 65536, 8192),
        ("gpu", True, 2, 32768, 16384),
        ("tpu", False, 1, 16384, None),  # not measured: one batch
    ],
)
def test_default_lanes(platform, clustered, devices, chunk, lanes):
    """Lanes per device by platform and cast, whatever the machine's cores (a CPU
    device is a core, `hgjax.host.cores`), shared among the devices."""

    class Device:
        pass

    Device.platform = platform
    assert default_lanes([Device()] * devices, chunk, clustered) == lanes


def test_chunk_size_changes_no_trial(runs):
    _, a, b = runs
    ta, tb = pd.read_parquet(a / "trials.parquet"), pd.read_parquet(b / "trials.parquet")
    assert len(ta) == 16
    pd.testing.assert_frame_equal(ta, tb)
    assert ta["outcome"].notna().all() and ta[["time_s", "force_residual"]].notna().all().all()


BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"


def test_compiling_is_called_once_as_xla_compiles(runs, tmp_path):
    """`run_sweep`'s `compiling` (the caller's imports beside the compile) runs once per
    run, after the trace and before XLA's compile, however many chunks run: here a new
    chunk size, whose program nobody kept."""
    sweep, a, _ = runs
    events, calls = [], []
    listener = lambda event, *_, **__: events.append(event)  # noqa: E731
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        run_sweep(
            sweep, tmp_path / "five", chunk_size=5, progress=False, report=False,
            compiling=lambda: calls.append(BACKEND_COMPILE in events),
        )  # fmt: skip
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert calls == [False], calls  # once, and XLA had compiled nothing before it
    assert BACKEND_COMPILE in events


def test_a_rerun_loads_its_program_and_gives_the_same_bytes(runs, tmp_path):
    """The first run of chunks of 3 kept its program (`program_cache`); the same sweep
    into a new directory loads it, untraced, and writes the very same table (and calls
    `compiling` once all the same)."""
    sweep, a, _ = runs
    assert json.loads((a / "run.json").read_text())["program_cached"] is False
    calls = []
    again = run_sweep(
        sweep, tmp_path / "again", chunk_size=3, progress=False, report=False,
        compiling=lambda: calls.append(1),
    )  # fmt: skip
    assert calls == [1]
    assert json.loads((again / "run.json").read_text())["program_cached"] is True
    assert (again / "trials.parquet").read_bytes() == (a / "trials.parquet").read_bytes()


def test_a_rerun_without_its_executable_compiles_the_kept_program(runs, tmp_path):
    """The first run also kept its executable, which XLA compiled there; without it, a
    rerun lowers the kept program and compiles it, and keeps the executable again only
    where XLA compiled it (one the compilation cache served does not load again)."""
    sweep, a, _ = runs
    kept = sorted((cache_dir() / program_cache.EXECUTABLES).glob("*.pkl"))
    assert kept, "the first runs kept no executable"
    for path in kept:
        path.unlink()
    hits = []
    listener = lambda event, **_: hits.append(event)  # noqa: E731
    jax.monitoring.register_event_listener(listener)
    try:
        again = run_sweep(sweep, tmp_path / "again", chunk_size=3, progress=False, report=False)
    finally:
        jax.monitoring.unregister_event_listener(listener)
    assert json.loads((again / "run.json").read_text())["program_cached"] is True
    assert (again / "trials.parquet").read_bytes() == (a / "trials.parquet").read_bytes()
    served = program_cache.CACHE_HITS in hits
    assert bool(list((cache_dir() / program_cache.EXECUTABLES).glob("*.pkl"))) is not served


def test_rerun_of_a_finished_run_changes_nothing(runs):
    sweep, a, _ = runs
    before = pd.read_parquet(a / "trials.parquet")
    run_sweep(sweep, a, chunk_size=5, progress=False, report=False)
    pd.testing.assert_frame_equal(before, pd.read_parquet(a / "trials.parquet"))


def test_a_run_directory_refuses_another_sweep(runs):
    _, a, _ = runs
    other = parse_sweep(TINY.replace("seed = 7", "seed = 8"), "other.toml")
    with pytest.raises(UserError, match="different sweep"):
        run_sweep(other, a, progress=False, report=False)


def test_report_of_a_real_run_has_every_table_and_figure(runs):
    _, a, _ = runs
    report = write_report(a).read_text()
    for name in (
        "summary.csv",
        "stats.json",
        "sphere_success.png",
        "concave_cube_success.png",
        "sphere_time.png",
    ):
        assert (a / name).stat().st_size > 0, name
        if name.endswith(".png"):
            assert name in report
    assert "## Experiment `sphere`" in report and "## Experiment `concave_cube`" in report
    assert "Fisher" in report and "ANOVA" in report


def test_killed_run_resumes_to_the_same_table(runs, tmp_path):
    _, a, _ = runs
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "hgjax.cli",
        "run",
        str(tmp_path / "tiny.toml"),
        "--out",
        str(out),
        "--chunk-size",
        "3",
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if list((out / "chunks").glob("*.parquet")) if (out / "chunks").exists() else []:
            break
        time.sleep(0.05)
    helpers = _descendants(proc.pid)  # the report's workers, started with the run
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert helpers, "the command starts its report workers before the trials"
    deadline = time.time() + 20
    while time.time() < deadline and _processes(helpers):
        time.sleep(0.1)
    assert not _processes(helpers), "workers outlived the run"
    done = list((out / "chunks").glob("*.parquet"))
    assert 0 < len(done) < 6, "the kill should land mid-run"
    assert not (out / "trials.parquet").exists()
    finished = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    pd.testing.assert_frame_equal(
        pd.read_parquet(a / "trials.parquet"), pd.read_parquet(out / "trials.parquet")
    )


def _processes(only=None) -> dict[int, int]:
    """{pid: parent pid} of every living process, or of those in `only` (Linux /proc;
    a zombie is not living)."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        pid = int(stat.parent.name)
        if only is not None and pid not in only:
            continue
        try:
            state, parent = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except OSError:
            continue
        if state != "Z":
            found[pid] = int(parent)
    return found


def _descendants(pid: int) -> list[int]:
    """Every living process below `pid`."""
    parents = _processes()
    below, frontier = [], [pid]
    while frontier:
        frontier = [p for p, parent in parents.items() if parent in frontier]
        below += frontier
    return below


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "no/such/sweep.toml", "--out", "x"], "no/such/sweep.toml"),
        (["report", "no/such/dir"], "no/such/dir"),
        (["scene", "concave_cub"], "concave_cube"),
        (["scene", "cube", "--scale", "0"], "--scale"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    r = subprocess.run([sys.executable, "-m", "hgjax.cli", *args], capture_output=True, text=True)
    lines = [line for line in r.stderr.splitlines() if not line.startswith("Failed to import")]
    assert r.returncode == 2
    assert len(lines) == 1 and lines[0].startswith("hgjax: ") and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_the_command_exits_at_once_with_its_output_written(tmp_path):
    """`hgjax` leaves by `os._exit` (`cli.entry`): what it printed reaches a pipe whole
    (the last line too, buffered until then), and its code is `main`'s."""
    sweep = Path(__file__).resolve().parent.parent / "sweeps" / "paper.toml"
    plan = [sys.executable, "-m", "hgjax.cli", "run", str(sweep), "--plan"]
    r = subprocess.run(plan, capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.splitlines()[-1].split()[:2] == ["total", "14800"], r.stdout
    missing = [sys.executable, "-m", "hgjax.cli", "run", "no/such/sweep.toml", "--plan"]
    r = subprocess.run(missing, capture_output=True, text=True)  # a UserError: main returns 2
    assert r.returncode == 2 and r.stderr.startswith("hgjax: ") and r.stderr.count("\n") == 1


def _run_cli(args, env=None, timeout=400):
    full = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "hgjax.cli", *args],
        capture_output=True,
        text=True,
        env=full,
        timeout=timeout,
    )


@pytest.mark.parametrize("devices, chunk", [(2, 6), (4, 12)])
def test_sharding_over_devices_changes_no_trial(runs, tmp_path, devices, chunk):
    """Each device steps its share of a chunk on the narrowest pool (`rollout.WIDTH`
    lanes): the program of that pool on one device, so every trial ends as it does
    there, to the bit. The last chunk (4 of 16 trials) is mostly padding: a device's
    share may be part real or none. Widths are compared in
    `test_a_lane_pool_changes_no_outcome`."""
    sweep, _, _ = runs
    a = run_sweep(
        sweep, tmp_path / "one_lane", chunk_size=chunk, lanes=1, progress=False, report=False
    )
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "run"
    flags = f"--xla_force_host_platform_device_count={devices}"

    def run_into(d):
        args = ["run", str(tmp_path / "tiny.toml"), "--out", str(d), "--chunk-size", str(chunk)]
        args += ["--lanes", str(devices), "--no-progress", "--no-report", "--profile"]
        return _run_cli(args, env={"XLA_FLAGS": flags})

    r = run_into(out)
    assert r.returncode == 0, r.stderr
    assert f"devices: {devices}" in r.stdout
    split = [line.split()[0] for line in r.stderr.splitlines() if line.strip()]  # --profile's
    for part in ("import", "mesh", "trace", "lower", "compile", "trials", "first", "total"):
        assert part in split, r.stderr
    assert json.loads((out / "run.json").read_text())["lanes"] == devices
    assert not (out / "report.md").exists() and "report.md" not in r.stdout  # --no-report
    tp, ta = pd.read_parquet(out / "trials.parquet"), pd.read_parquet(a / "trials.parquet")
    exact = ta.select_dtypes(exclude="float").columns
    pd.testing.assert_frame_equal(tp[exact], ta[exact])
    pd.testing.assert_frame_equal(tp, ta, check_exact=False, rtol=1e-5, atol=1e-7)
    if devices == 2:  # again: the sharded program's kept executable, loaded, the same bytes
        again = run_into(tmp_path / "again")
        assert again.returncode == 0, again.stderr
        split = [line.split()[0] for line in again.stderr.splitlines() if line.strip()]
        assert "compile" in split and "lower" not in split, again.stderr
        assert (tmp_path / "again/trials.parquet").read_bytes() == (
            out / "trials.parquet"
        ).read_bytes()


STUDY = """
name = "small_study"
seed = 3
[defaults]
controllers = ["convex", "switching"]
step_sizes_mm = [1, 2]
[[experiment]]
id = "sphere"
objects = ["sphere"]
orientations_deg = []
trials = 4
step_sizes_mm = [2, 4]
[[experiment]]
id = "concave_cube"
objects = ["concave_cube"]
orientations_deg = {start = 0, stop = 90, step = 15}
trials = 2
[[experiment]]
id = "cylinder"
objects = ["capped_cylinder"]
orientations_deg = [0, 15]
trials = 4
"""
"""The study's findings at CI size: the small steps, where the study's controllers mostly
succeed on flat and convex objects."""


@pytest.fixture(scope="module")
def small_study(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "run"
    return pd.read_parquet(
        run_sweep(
            parse_sweep(STUDY, "study.toml"), out, chunk_size=64, progress=False, report=False
        )
        / "trials.parquet"
    )


def _paired(table, experiment):
    """The experiment's convex-only and switching trials, paired by pose."""
    g = table[table["experiment"] == experiment]
    keys = ["object", "scale", "step_size_mm", "orientation_deg", "trial"]
    return g[g["controller"] == "convex"].merge(
        g[g["controller"] == "switching"], on=keys, suffixes=("_c", "_s")
    )


def test_controllers_agree_on_the_sphere(small_study):
    """On a convex surface the curvature estimate never says concave: the switching
    controller is the convex-only one, trial by trial on the same poses."""
    pairs = _paired(small_study, "sphere")
    assert len(pairs) == 8  # 2 step sizes x 4 trials
    for column in ("outcome", "n_probes", "time_s"):
        assert (pairs[f"{column}_c"] == pairs[f"{column}_s"]).all(), column


@pytest.mark.parametrize(
    "experiment, orientations",
    [("concave_cube", None), ("cylinder", (0.0, 15.0))],
    ids=["concave_cube", "capped_cylinder_0_15"],
)
def test_switching_beats_convex_on_concave_objects(small_study, experiment, orientations):
    """The study's finding: switching far ahead on the concave cube, and on the capped
    cylinder where a fingertip lands in the dish (0-15°), significant by Fisher's test."""
    g = small_study[small_study["experiment"] == experiment]
    if orientations is not None:
        assert set(g["orientation_deg"]) == set(orientations)
    res = stats.fisher_controller(g)
    rate = g.groupby("controller")["success"].mean()
    assert rate["switching"] > rate["convex"], rate.to_dict()
    assert res["p"] < stats.ALPHA, (res["table"], res["p"])


def _random_sweep(trials: int, steps: str) -> str:
    return f"""
name = "fuzz"
seed = 11
[defaults]
trials = {trials}
controllers = ["convex", "switching"]
step_sizes_mm = {steps}
pose = "random"
position_sd_mm = 3.0
[sensing]
noise_deg = 5.0
[[experiment]]
id = "all"
objects = ["sphere", "cube", "concave_cube", "capped_cylinder"]
"""


def _assert_finite_and_classified(table):
    # orientation_deg and perturb_deg are NaN by design for random poses: check the results.
    numeric = table.select_dtypes("number").drop(columns=["orientation_deg", "perturb_deg"])
    assert numeric.notna().all().all() and (abs(numeric) < float("inf")).all().all()
    assert table["outcome"].isin(OUTCOMES).all()
    assert (table["success"] == (table["outcome"] == "done")).all()


def test_random_poses_and_noisy_normals_stay_finite(small_study, tmp_path):
    out = run_sweep(
        parse_sweep(_random_sweep(2, "[2, 7]"), "fuzz.toml"),
        tmp_path / "run",
        chunk_size=8,
        progress=False,
        report=False,
    )
    _assert_finite_and_classified(pd.read_parquet(out / "trials.parquet"))


@pytest.mark.slow
def test_thousands_of_random_trials_stay_finite(tmp_path):
    out = run_sweep(
        parse_sweep(_random_sweep(100, "[1, 3, 5, 8]"), "fuzz.toml"),
        tmp_path / "run",
        chunk_size=400,
        progress=False,
        report=False,
    )
    table = pd.read_parquet(out / "trials.parquet")
    assert len(table) == 3200
    _assert_finite_and_classified(table)
