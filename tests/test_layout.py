"""The layout says which code is traced: `hgjax.trial` imports no host, analysis or
reference code, and the analysis no JAX; the public import paths are the modules
themselves."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "hgjax"


def _imports(package: str) -> dict[str, set[str]]:
    """{module file: top-level names it imports} for every module of `package`."""
    out = {}
    for path in sorted((ROOT / package).glob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        out[path.name] = names
    return out


@pytest.mark.parametrize(
    "package, forbidden, allowed",
    [
        (
            "trial",
            ("hgjax.host", "hgjax.analysis", "hgjax.reference", "pandas", "scenes.objects"),
            (),
        ),
        # The analysis may read the parameters' names, nothing else of the trial.
        (
            "analysis",
            ("jax", "mujoco", "hgjax.trial", "hgjax.host.runner"),
            ("hgjax.trial.params",),
        ),
        ("reference", ("hgjax.host", "hgjax.analysis"), ()),
    ],
)
def test_a_layer_imports_nothing_of_the_layers_it_must_not_know(package, forbidden, allowed):
    def within(name, prefixes):
        return any(name == p or name.startswith(p + ".") for p in prefixes)

    for module, names in _imports(package).items():
        bad = sorted(n for n in names if within(n, forbidden) and not within(n, allowed))
        assert not bad, f"hgjax/{package}/{module} imports {bad}"


@pytest.mark.parametrize(
    "public, module",
    [
        ("hgjax.params", "hgjax.trial.params"),
        ("hgjax.rollout", "hgjax.trial.rollout"),
        ("hgjax.sweep", "hgjax.host.sweep"),
        ("hgjax.runner", "hgjax.host.runner"),
        ("hgjax.report", "hgjax.analysis.report"),
        ("hgjax.stats", "hgjax.analysis.stats"),
    ],
)
def test_a_public_path_is_the_module_itself(public, module):
    assert importlib.import_module(public) is importlib.import_module(module)


def test_the_package_exports_what_a_user_needs():
    import hgjax
    from hgjax.analysis.report import write_report
    from hgjax.api import run_sweep, simulate_trial
    from hgjax.host.sweep import load_sweep, parse_sweep
    from hgjax.trial.laws import Controller, Sensed
    from hgjax.trial.params import ControllerParams

    assert (hgjax.run_sweep, hgjax.simulate_trial) == (run_sweep, simulate_trial)
    assert (hgjax.load_sweep, hgjax.parse_sweep) == (load_sweep, parse_sweep)
    assert (hgjax.Controller, hgjax.Sensed) == (Controller, Sensed)
    assert (hgjax.ControllerParams, hgjax.write_report) == (ControllerParams, write_report)
    with pytest.raises(AttributeError):
        hgjax.no_such_name  # noqa: B018
