"""One trial of a finished run, probe by probe: which trial, and its per-probe record.

`load_run` reads a run directory (`trials.parquet`, `sweep.toml`, `records.parquet` if
the run kept records); `select` finds a trial by its id or by a filter over the table's
columns, `typical` a typical one; a `Replay` is one trial's per-probe record beside its
row, read from records.parquet (`recorded`) or made from a trial simulated again
(`hgjax.seeing.replay`, the layer that runs JAX), in the rows of records.parquet either
way (`from_rows`). A trial depends on its inputs, the sweep's parameters and the backend
alone, so a replay on the machine that ran it is the same trial; `mismatch` says where
one is not (another backend). No JAX here.
"""

from __future__ import annotations

import dataclasses
import operator
import re
from pathlib import Path

import numpy as np
import pandas as pd

from hgjax.errors import UserError
from hgjax.host.sweep import Sweep, parse_sweep
from hgjax.trial.params import ControllerParams
from scenes.scene import FINGERS

CONTACT_ATOL = 1e-6
"""How far (m) a replayed final contact may be from the run's: the float32 program's
last bits, which another shape of the same program may round differently."""
_OPS = {"=": operator.eq, "!=": operator.ne, "<=": operator.le, ">=": operator.ge}
_OPS |= {"<": operator.lt, ">": operator.gt}
_TERM = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(!=|<=|>=|=|<|>)\s*(.*?)\s*$")


@dataclasses.dataclass(frozen=True)
class Run:
    """A finished run directory."""

    path: Path
    trials: pd.DataFrame  # trials.parquet, indexed by trial_id
    sweep: Sweep
    records: pd.DataFrame | None  # records.parquet, if the run kept records


@dataclasses.dataclass(frozen=True)
class Replay:
    """One trial's per-probe record (P = n_probes + 1 entries, index 0 = the first touch)
    beside its row of the run."""

    row: pd.Series  # the trial's row of trials.parquet (its name is the trial id)
    x: np.ndarray  # (P, k, 3) contacts, m (world)
    n: np.ndarray  # (P, k, 3) sensed normals
    phase: np.ndarray  # (P, k) int32 `machine.Phase` as the record shows it
    force: np.ndarray  # (P,) |f_n|
    moment: np.ndarray  # (P,) |m_n|, m
    t: np.ndarray  # (P,) simulated time, s
    outcome: str  # the replay's outcome label (the run's, for a recorded trial)
    recorded: bool  # from the run's records.parquet, not simulated again
    params: ControllerParams  # its experiment's parameters (the done thresholds...)

    @property
    def trial_id(self) -> int:
        return int(self.row.name)


def load_run(path: str | Path, sweep: Sweep | None = None) -> Run:
    """Read a run directory; every problem is one `UserError` line. `sweep`: the run's
    sweep as loaded from its file, if at hand (else read from the run, `read_sweep`)."""
    from hgjax.analysis.report import load_trials

    run = Path(path)
    trials = load_trials(run)
    if "trial_id" not in trials.columns:
        raise UserError(f"{run / 'trials.parquet'}: missing column trial_id")
    trials = trials.set_index("trial_id", drop=False).rename_axis(None)
    records = None
    if (run / "records.parquet").is_file():
        records = pd.read_parquet(run / "records.parquet")
    sweep = read_sweep(run, trials) if sweep is None else sweep
    return Run(path=run, trials=trials, sweep=sweep, records=records)


def read_sweep(run: Path, trials: pd.DataFrame) -> Sweep:
    """The run's `sweep.toml`. Relative mesh paths in it are relative to the sweep file's
    folder, which the run does not keep: they are tried against the run directory, then
    against the folders above each mesh the table names (its `object_spec`, absolute).
    Controllers named by import path are imported from that folder or the working one."""
    path = run / "sweep.toml"
    try:
        text = path.read_text()
    except OSError as err:
        raise UserError(f"{path}: cannot read it ({err.strerror or err})") from None
    specs = trials["object_spec"].unique() if "object_spec" in trials else []
    meshes = [Path(s) for s in specs if Path(s).is_absolute()]
    bases = [run] + [p for mesh in meshes for p in mesh.parents]
    first = None
    for base in dict.fromkeys(bases):
        try:
            sweep = parse_sweep(text, source=str(path), base_dir=base)
        except UserError as err:
            first = first or err
            continue
        return dataclasses.replace(sweep, path=base / "sweep.toml")
    raise first


def select(trials: pd.DataFrame, spec: str) -> int:
    """The trial id that `spec` names: an id (`17`), or a filter of `column op value`
    terms joined by commas, of which the first trial in the table that meets them all
    (`experiment=concave_cube,success=false`; op one of = != < > <= >=).

    Raises:
      UserError: no such id, an unknown column or an unreadable value, or no trial
        meets the filter.
    """
    spec = spec.strip()
    if re.fullmatch(r"\d+", spec):
        tid = int(spec)
        if tid not in trials.index:
            raise UserError(
                f"--trial {spec}: no such trial; the run's trial ids are "
                f"{trials.index.min()}–{trials.index.max()}"
            )
        return tid
    keep = np.ones(len(trials), bool)
    for term in spec.split(","):
        keep &= _meets(trials, term, spec)
    if not keep.any():
        raise UserError(f"--trial {spec}: no trial of the run meets it")
    return int(trials.index[np.argmax(keep)])


def _meets(trials: pd.DataFrame, term: str, spec: str) -> np.ndarray:
    match = _TERM.match(term)
    if match is None:
        raise UserError(
            f"--trial {spec}: {term.strip()!r} is not a trial id nor a term 'column=value' "
            "(e.g. experiment=concave_cube,success=false)"
        )
    name, op, text = match.groups()
    if name not in trials.columns:
        import difflib

        near = difflib.get_close_matches(name, trials.columns, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise UserError(f"--trial {spec}: the run's table has no column {name!r}{hint}")
    column = trials[name]
    if column.dtype == bool:
        words = {"true": True, "1": True, "false": False, "0": False}
        if text.lower() not in words:
            raise UserError(f"--trial {spec}: {name} is true or false, not {text!r}")
        value = words[text.lower()]
    elif pd.api.types.is_numeric_dtype(column):
        try:
            value = float(text)
        except ValueError:
            raise UserError(f"--trial {spec}: {name} is a number, not {text!r}") from None
    else:
        value, column = text, column.astype(str)
        if op not in ("=", "!="):
            raise UserError(f"--trial {spec}: {name} is text; compare it with = or !=")
    return np.asarray(_OPS[op](column, value), bool)


def typical(trials: pd.DataFrame, success: bool, outcome: str | None = None) -> int | None:
    """A typical trial: among the successes (or the failures ending `outcome`, default
    the commonest failure outcome), the one of median probe count (the first in the table
    on a tie). None when there is none."""
    pool = trials[trials["success"].astype(bool) == success]
    if not success:
        if outcome is None and len(pool):
            outcome = pool["outcome"].value_counts().index[0]  # ties: first in the table
        pool = pool[pool["outcome"] == outcome]
    if pool.empty:
        return None
    probes = pool["n_probes"].to_numpy(float)
    return int(pool.index[np.argmin(np.abs(probes - np.median(probes)))])


def experiment_params(run: Run) -> dict[str, ControllerParams]:
    """Each experiment's parameters, by id; refused if the table has another."""
    params = {e.id: e.params() for e in run.sweep.experiments}
    unknown = sorted(set(run.trials["experiment"]) - set(params))
    if unknown:
        raise UserError(
            f"{run.path}: experiment(s) {', '.join(unknown)} of trials.parquet are not in "
            "its sweep.toml"
        )
    return params


def from_rows(row: pd.Series, rows: pd.DataFrame, outcome, recorded: bool, params) -> Replay:
    """A `Replay` from rows in the format of records.parquet (`columns.record_rows`)."""
    rows = rows.sort_values(["probe"], kind="stable")
    by = [rows[rows["finger"] == f] for f in FINGERS]
    x = np.stack([b[["x", "y", "z"]].to_numpy(float) for b in by], axis=1)
    n = np.stack([b[["nx", "ny", "nz"]].to_numpy(float) for b in by], axis=1)
    first = by[0]
    return Replay(
        row=row,
        x=x,
        n=n,
        phase=np.stack([b["phase"].to_numpy(np.int32) for b in by], axis=1),
        force=first["force_residual"].to_numpy(float),
        moment=first["moment_residual"].to_numpy(float),
        t=first["t"].to_numpy(float),
        outcome=str(row["outcome"]) if outcome is None else outcome,
        recorded=recorded,
        params=params,
    )


def final_contacts(row: pd.Series, what: str = "contact") -> np.ndarray:
    """The row's final contacts (`what` = "contact") or normals ("normal"), (k, 3)."""
    return np.array([[row[f"{what}_{f}_{a}"] for a in "xyz"] for f in FINGERS], float)


def mismatch(r: Replay) -> str | None:
    """Where the replay differs from the run's row (outcome, probes, final contacts
    beyond `CONTACT_ATOL`), or None."""
    row = r.row
    diffs = []
    if r.outcome != row["outcome"]:
        diffs.append(f"outcome {r.outcome}, the run {row['outcome']}")
    if len(r.x) - 1 != int(row["n_probes"]):
        diffs.append(f"{len(r.x) - 1} probes, the run {int(row['n_probes'])}")
    elif not np.allclose(r.x[-1], final_contacts(row), rtol=0, atol=CONTACT_ATOL):
        err = np.abs(r.x[-1] - final_contacts(row)).max()
        diffs.append(f"final contacts {1e3 * err:.3g} mm from the run's")
    return "; ".join(diffs) or None
