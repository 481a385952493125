"""The examples run, at a tiny size: `examples/shrinking_step.py`, a law of one's own
against the built-ins on the concave cube, through the Python API, report included."""

from __future__ import annotations

import importlib
from pathlib import Path

import jax

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_the_shrinking_step_example_runs_against_the_builtins(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    example = importlib.import_module("shrinking_step")
    with jax.enable_x64(False):  # as `python examples/shrinking_step.py` runs
        table = example.main(tmp_path / "run", trials=1)
    mine = "shrinking_step:shrinking"
    assert list(table["controller"].unique()) == ["convex", "switching", mine]
    assert len(table) == 3 * 5 * 2  # controllers x step sizes x orientations, 1 trial each
    report = (tmp_path / "run" / "report.md").read_text()
    assert "| convex-only success | switching success | shrinking success |" in report
    assert (tmp_path / "run" / "concave_cube_success.png").read_bytes()[:4] == b"\x89PNG"
