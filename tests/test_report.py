"""write_report end to end on a synthetic but realistic sweep."""

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from hgjax.analysis.report import write_report
from hgjax.errors import UserError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FAILURES = ["timeout_equilibrium", "timeout_cycling", "lost_contact", "unreachable"]


def synthetic_trials(seed=0, n=8, controllers=("convex", "switching")):
    """Trials shaped like a sweep: the switching controller (and any other but convex)
    wins on concave objects, large steps fail, failures time out at 400 s."""
    rng = np.random.default_rng(seed)
    steps = [2.0, 6.0, 12.0]
    plan = [
        ("sphere", "sphere", 1.0, [np.nan], 0.0),
        ("concave_cube", "concave_cube", 1.0, [0.0, 45.0, 90.0], 0.45),
        ("size", "concave_cube", 1.5, [0.0, 45.0], 0.4),
        ("size", "concave_cube", 0.5, [0.0, 45.0], 0.3),
        ("random_pose", "capped_cylinder", 1.0, [np.nan], 0.2),
        ("random_pose", "concave_cube", 1.0, [np.nan], 0.4),
    ]
    rows = []
    for exp, obj, scale, orients, concave_gain in plan:
        for ctrl in controllers:
            for step in steps:
                for orient in orients:
                    p = 0.9 - 0.05 * step - (concave_gain if ctrl == "convex" else 0)
                    for k in range(n):
                        ok = bool(rng.random() < np.clip(p, 0.02, 0.98))
                        rows.append(
                            {
                                "experiment": exp,
                                "object": obj,
                                "scale": scale,
                                "controller": ctrl,
                                "step_size_mm": step,
                                "orientation_deg": orient,
                                "seed": 100 + k,
                                "trial": k,
                                "success": ok,
                                "outcome": "done" if ok else str(rng.choice(FAILURES)),
                                "time_s": float(rng.gamma(4, 5 + step) if ok else 400.0),
                                "n_probes": int(rng.integers(3, 150)),
                                "force_residual": float(rng.uniform(0, 0.2)),
                                "moment_residual": float(rng.uniform(0, 0.01)),
                                "final_x": float(rng.normal()),  # an extra column to ignore
                            }
                        )
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    synthetic_trials().to_parquet(run / "trials.parquet")
    (run / "run.json").write_text(json.dumps({"wall_s": 12.5, "device": "cpu"}))
    (run / "sweep.toml").write_text("# ignored\n")
    path = write_report(run)
    return run, path


def expected_figures():
    names = [
        f"{e}_{k}.png"
        for e in ("sphere", "concave_cube", "size", "random_pose")
        for k in ("success", "time")
    ]
    return names + ["concave_cube_success_map.png", "size_success_map.png"]


def test_every_file_written(report_dir):
    run, path = report_dir
    assert path == run / "report.md"
    for name in ["report.md", "summary.csv", "stats.json", *expected_figures()]:
        assert (run / name).is_file(), name
    assert not (run / "sphere_success_map.png").exists()
    assert not (run / "random_pose_success_map.png").exists()
    assert not list(run.glob(".*tmp")), "temporary files left behind"


def test_pngs_are_real(report_dir):
    run, _ = report_dir
    for name in expected_figures():
        data = (run / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert 15_000 < len(data) < 2_000_000, (name, len(data))


@pytest.mark.parametrize("processes", [2, "many"])
def test_a_report_drawn_in_workers_is_the_same_files(report_dir, tmp_path, processes):
    """`hgjax run` draws the figures in its workers, a share each, beside the statistics
    (on a host of `REPORT_CORES` or more, the experiments' statistics in them too);
    every file must be the one `write_report` alone writes, byte for byte."""
    from hgjax.host.workers import REPORT_CORES, Workers

    run, _ = report_dir
    other = tmp_path / "run"
    other.mkdir()
    for name in ("trials.parquet", "run.json", "sweep.toml"):
        (other / name).write_bytes((run / name).read_bytes())
    n = REPORT_CORES if processes == "many" else processes
    with Workers(["hgjax.analysis.figures", "hgjax.analysis.stats"], n) as workers:
        pids = {workers.submit(os.getpid).result() for _ in range(4)}
        write_report(other, workers)
    assert os.getpid() not in pids
    written = sorted(p.name for p in other.iterdir())
    assert written == sorted(p.name for p in run.iterdir())
    for name in written:
        assert (other / name).read_bytes() == (run / name).read_bytes(), name


def test_figure_shares_keep_every_job_once_and_each_kind_together():
    from hgjax.analysis.figures import shares

    jobs = [(kind, i) for i in range(6) for kind in ("success", "success_map", "time")][:16]
    for n in (1, 2, 3, 5, 40):
        cut = shares(jobs, n)
        assert len(cut) == min(n, len(jobs))
        assert sorted(j for share in cut for j in share) == sorted(jobs)
        assert max(map(len, cut)) - min(map(len, cut)) <= 1
        kinds = [job[0] for share in cut for job in share]
        assert kinds == sorted(kinds)  # each kind a run: few layouts made afresh


def test_stats_json_and_summary(report_dir):
    run, _ = report_dir
    stats = json.loads((run / "stats.json").read_text())
    assert set(stats) == {"sphere", "concave_cube", "size", "random_pose"}
    assert stats["size"]["objects"] == ["concave_cube x0.5", "concave_cube x1.5"]
    assert "C(orientation) + C(object)" in stats["size"]["anova"]["formula"]
    assert stats["sphere"]["anova"]["formula"] == "time_s ~ C(controller) * C(step_size)"
    assert stats["concave_cube"]["fisher"]["p"] < 0.05
    summary = pd.read_csv(run / "summary.csv")
    assert summary["n"].sum() == len(synthetic_trials())
    assert {"success_rate", "time_mean", "time_sd", "n_probes_mean"} <= set(summary.columns)


def test_report_mentions_experiments_figures_and_findings(report_dir):
    _, path = report_dir
    md = path.read_text()
    for exp in ("sphere", "concave_cube", "size", "random_pose"):
        assert f"## Experiment `{exp}`" in md
    for name in expected_figures():
        assert f"]({name})" in md, name
    assert "Run: " in md and "wall time 12.5 s" in md
    assert "Fisher p = " in md
    assert "The switching controller succeeded in" in md
    assert "| term | df | F | p |" in md
    assert "timeout_equilibrium" in md
    assert "nan" not in md.lower().replace("nanos", "")


def test_no_significant_difference_is_said(tmp_path):
    df = synthetic_trials(seed=1)
    df = df[df["experiment"] == "sphere"].copy()
    df["success"] = np.tile([True, False], len(df) // 2)  # same rate for both controllers
    df.loc[~df["success"], "outcome"] = "timeout_cycling"
    df.loc[df["success"], "outcome"] = "done"
    df.to_parquet(tmp_path / "trials.parquet")
    md = write_report(tmp_path).read_text()
    assert "no significant difference (Fisher p = 1)" in md


def test_missing_directory_or_file_or_column_is_user_error(tmp_path):
    with pytest.raises(UserError, match="no such run directory"):
        write_report(tmp_path / "nope")
    with pytest.raises(UserError, match="trials.parquet: missing"):
        write_report(tmp_path)
    synthetic_trials().drop(columns=["outcome", "time_s"]).to_parquet(tmp_path / "trials.parquet")
    with pytest.raises(UserError, match="missing column.*outcome, time_s"):
        write_report(tmp_path)
    (tmp_path / "trials.parquet").write_text("not parquet")
    with pytest.raises(UserError, match="cannot read"):
        write_report(tmp_path)


def test_degenerate_experiment_still_reports(tmp_path):
    df = synthetic_trials(n=3)
    df = df[(df["experiment"] == "size") & (df["controller"] == "convex")].copy()
    df["success"] = False
    df["outcome"] = "timeout_equilibrium"
    df.to_parquet(tmp_path / "trials.parquet")
    md = write_report(tmp_path).read_text()
    stats = json.loads((tmp_path / "stats.json").read_text())["size"]
    assert stats["fisher"]["p"] == 1.0 and "degenerate" in stats["fisher"]["note"]
    assert stats["chi2_step"]["convex"]["p"] is None
    assert stats["anova_successful"]["error"]
    assert stats["failures"]["equilibrium_share"] == 1.0
    assert "no Fisher test" in md and "100% were equilibria" in md
    assert (tmp_path / "size_time.png").read_bytes()[:8] == PNG_MAGIC


def test_the_report_command_imports_no_jax_and_prints_its_parts(report_dir, tmp_path):
    """`hgjax report --profile` of a run that is no sensitivity sweep: the report's parts
    on stderr, and neither JAX nor the mesh builders imported (2 s of its start)."""
    run, _ = report_dir
    for name in ("trials.parquet", "run.json", "sweep.toml"):
        (tmp_path / name).write_bytes((run / name).read_bytes())
    code = (
        "import sys; from hgjax.cli import main; rc = main(['report', sys.argv[1], '--profile']);"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'trimesh', 'mujoco'}));"
        "sys.exit(rc)"
    )
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [f"wrote {tmp_path / 'report.md'}", "[]"]
    parts = [line.split()[0] for line in r.stderr.splitlines()]
    assert parts == [
        "report", "import", "load", "statistics", "figures", "success", "success_map", "time",
        "markdown", "total",
    ]  # fmt: skip
    for name in sorted(p.name for p in run.iterdir()):
        assert (tmp_path / name).read_bytes() == (run / name).read_bytes(), name


MINE = "mylab.laws:hysteresis"


def test_a_third_controller_is_a_level_of_the_controller_factor_everywhere(tmp_path):
    """A controller of one's own beside the built-ins: Fisher against each of them (Holm
    over the pairs), a level of the ANOVA, a column of every table, a colour and a label
    of its own in the figures; the study's checks see the built-ins alone."""
    from scipy.stats import fisher_exact

    from hgjax.analysis import figures, study

    df = synthetic_trials(n=6, controllers=("convex", "switching", MINE))
    df.to_parquet(tmp_path / "trials.parquet")
    md = write_report(tmp_path).read_text()
    stats = json.loads((tmp_path / "stats.json").read_text())["concave_cube"]
    g = df[df["experiment"] == "concave_cube"]

    assert list(stats["success"]) == ["convex", "switching", MINE]
    assert stats["fisher"]["rows"] == ["switching", "convex"]  # the study's comparison stays
    pairs = stats["fisher_pairwise"]
    assert [(r["controller"], r["against"]) for r in pairs] == [
        (MINE, "convex"),
        (MINE, "switching"),
    ]
    ps = []
    for r in pairs:
        table = [
            [int(v.sum()), int((~v).sum())]
            for v in (g.loc[g["controller"] == c, "success"] for c in (MINE, r["against"]))
        ]
        assert r["table"] == table
        ps.append(fisher_exact(table)[1])
        assert r["p"] == pytest.approx(ps[-1])
    low, high = sorted(ps)  # Holm by hand, two tests
    holm = {low: min(1.0, 2 * low), high: max(min(1.0, 2 * low), high)}
    assert [r["p_holm"] for r in pairs] == pytest.approx([holm[p] for p in ps])
    assert stats["anova"]["terms"]["controller"]["df"] == 2  # three levels
    assert set(stats["chi2_step"]) == set(stats["failures"]["by_controller"]) == {
        "convex", "switching", MINE,
    }  # fmt: skip

    assert "| convex-only success | switching success | hysteresis success |" in md
    assert "The hysteresis controller succeeded in" in md and "Holm-adjusted" in md
    assert "| hysteresis | convex-only |" in md and "| hysteresis | switching |" in md
    assert "as convex-only / switching / hysteresis:" in md
    head = next(line for line in md.splitlines() if line.startswith("| step size (mm)"))
    assert head.endswith("| convex-only | switching | hysteresis |")

    ctrls = ["convex", "switching", MINE]
    assert len({figures.colour(c, ctrls) for c in ctrls}) == 3
    ax = figures.success_figure(g.assign(body=g["object"]), "concave_cube").axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "convex-only", "switching", "hysteresis",
    ]  # fmt: skip
    builtins = df[df["controller"] != MINE]
    assert study.study_rows(df) == study.study_rows(builtins)
