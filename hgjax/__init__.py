"""hgjax: batched haptic grasp search in MuJoCo-MJX.

The package in layers (README, "Architecture"): `hgjax.trial`, one trial as pure JAX,
the only code that is traced; `hgjax.host`, a sweep run on the host; `hgjax.analysis`,
statistics, figures and the report of a run; `hgjax.reference`, the plain NumPy and
MuJoCo C references the trial is tested against; and the commands, `hgjax.cli` and
`hgjax.bench`. The scene data (hand, objects, triangle arrays) is in `scenes`.

The names a user needs are importable from here; each is imported when first used, so
`import hgjax` stays light: `run_sweep` and `simulate_trial` (`hgjax.api`, the Python
entry points), `Controller` and `Sensed` (a controller of one's own, `hgjax.trial.laws`),
the sweep's `load_sweep` and `parse_sweep`, and the vocabulary.
"""

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "ControllerParams": "hgjax.trial.params",
    "Controller": "hgjax.trial.laws",
    "Sensed": "hgjax.trial.laws",
    "Phase": "hgjax.names",
    "load_sweep": "hgjax.host.sweep",
    "parse_sweep": "hgjax.host.sweep",
    "run_sweep": "hgjax.api",
    "simulate_trial": "hgjax.api",
    "TrialRecord": "hgjax.api",
    "write_report": "hgjax.analysis.report",
    "UserError": "hgjax.errors",
    "Outcome": "hgjax.names",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hgjax' has no attribute {name!r}")
