"""The run directory: what a run writes, and how a rerun finds where it stopped.

It holds the sweep it was made from (`sweep.toml`), one parquet file per finished chunk
(`chunks/`), and, once every trial is in, `trials.parquet` and `run.json` (the report's
files are `hgjax.analysis.report`'s). Every file is written atomically. A directory
holding another sweep is refused if any of its trials finished; one in which none did
holds nothing to protect and is taken over.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import pandas as pd

from hgjax import __version__
from hgjax.errors import UserError
from hgjax.files import atomic_write
from hgjax.host.sweep import Sweep

SWEEP = "sweep.toml"
CHUNKS = "chunks"
TABLE = "trials.parquet"
INFO = "run.json"


def _chunk_files(out: Path) -> list[Path]:
    return sorted((out / CHUNKS).glob("*.parquet"))


def claim(out: Path, sweep: Sweep) -> Path:
    """Make `out` the run directory of `sweep`, or check that it already is."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: --out must be a directory, and this is a file")
    saved = out / SWEEP
    if saved.is_file() and saved.read_text() != sweep.text:
        if _chunk_files(out) or (out / TABLE).exists():
            raise UserError(
                f"{out}: this directory holds a run of a different sweep ({saved}); "
                "use another --out or remove it"
            )
    out.mkdir(parents=True, exist_ok=True)
    if not (saved.is_file() and saved.read_text() == sweep.text):
        atomic_write(saved, lambda p: p.write_text(sweep.text))
    (out / CHUNKS).mkdir(exist_ok=True)
    return out


def finished_chunks(out: Path) -> pd.DataFrame:
    """Every finished chunk's rows (an empty frame when none)."""
    files = _chunk_files(out)
    if not files:
        return pd.DataFrame()
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def finished_ids(out: Path) -> set[int]:
    """The trial ids of every finished chunk."""
    done = finished_chunks(out)
    return set(done["trial_id"]) if len(done) else set()


def write_chunk(out: Path, table: pd.DataFrame) -> Path:
    """A finished chunk's rows, named by its first and last trial."""
    first, last = int(table["trial_id"].iloc[0]), int(table["trial_id"].iloc[-1])
    path = out / CHUNKS / f"{first:07d}-{last:07d}.parquet"
    return atomic_write(path, lambda p: table.to_parquet(p, index=False))


def wait_for_all(out: Path, trials: pd.DataFrame, processes: int, timeout_s: float = 3600.0):
    """All trials' rows in trial order; with several processes, wait for the others' chunks."""
    t0 = time.perf_counter()
    while True:
        done = finished_chunks(out)
        if len(done) and set(done["trial_id"]) >= set(trials["trial_id"]):
            break
        if processes == 1 or time.perf_counter() - t0 > timeout_s:
            raise UserError(f"{out}: chunks are missing for some trials; rerun to finish them")
        time.sleep(1.0)
    done = done.drop_duplicates("trial_id").sort_values("trial_id", ignore_index=True)
    return done[list(trials.columns) + [c for c in done.columns if c not in trials.columns]]


def write_table(out: Path, table: pd.DataFrame, name: str = TABLE) -> Path:
    return atomic_write(out / name, lambda p: table.to_parquet(p, index=False))


def write_info(out: Path, **info) -> dict:
    """`run.json`: the run's counts and times as given, with the devices and versions."""
    import jax
    import mujoco

    info["versions"] = {
        "hgjax": __version__,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
    }
    atomic_write(out / INFO, lambda p: p.write_text(json.dumps(info, indent=2)))
    return info
