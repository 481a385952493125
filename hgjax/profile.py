"""Where a run's time goes: named wall-clock parts, printed by `hgjax run --profile`.

Code that does a part of a run wraps it in `part("name")`; a name with a slash
("report/figures") is a sub-part, shown indented under its parent. Nothing is kept
unless profiling was started (`start`, or `HGJAX_PROFILE=1` in the environment), so
the parts cost nothing in a plain run. Parts of the same name add up.
"""

from __future__ import annotations

import contextlib
import os
import time

_parts: dict[str, float] | None = {} if os.environ.get("HGJAX_PROFILE") == "1" else None
_marks: dict[str, float] = {}
_before: dict[str, float] | None = None
"""The parts as they stood at the first mark (`mark`): what came before it."""
_t0 = time.perf_counter()


def start() -> None:
    """Keep the parts from now on (`hgjax run --profile`)."""
    global _parts
    if _parts is None:
        _parts = {}


def enabled() -> bool:
    return _parts is not None


@contextlib.contextmanager
def part(name: str):
    """Time the body as the part `name` (added to any earlier time of that name)."""
    if _parts is None:
        yield
        return
    _parts.setdefault(name, 0.0)  # ordered by when each part first began
    t = time.perf_counter()
    try:
        yield
    finally:
        add(name, time.perf_counter() - t)


def add(name: str, seconds: float) -> None:
    """Add `seconds` measured elsewhere to the part `name`."""
    if _parts is not None:
        _parts[name] = _parts.get(name, 0.0) + seconds


def mark(name: str) -> None:
    """Note the moment `name` happened, as seconds since this module was imported
    (the first one of that name is kept). At the first mark of all, the parts so far are
    kept too: the table shows how much of each came before it (`before`)."""
    global _before
    if _parts is not None:
        _marks.setdefault(name, since_import())
        if _before is None:
            _before = dict(_parts)


def before() -> dict[str, float]:
    """The parts as they stood at the first mark: name -> seconds (empty before one)."""
    return dict(_before or {}) if _parts is not None else {}


def parts() -> dict[str, float]:
    """The parts so far, in the order they first began: name -> seconds."""
    return dict(_parts or {})


def since_import() -> float:
    """Seconds since this module was imported (about the process's start)."""
    return time.perf_counter() - _t0


def marks() -> dict[str, float]:
    """The moments noted so far (`mark`): name -> seconds since import."""
    return dict(_marks) if _parts is not None else {}


def table(total: float | None = None) -> str:
    """The parts as an aligned table, sub-parts indented under their parents, then the
    moments noted (`name at`) and the total wall time, when given. Once a moment was
    noted, a second column says how much of each part came before the first one
    (`before`: the work on the way to the first trial, where a run marks it)."""
    early = before()
    first = next(iter(marks()), None)
    rows = [
        ("  " * name.count("/") + name.rsplit("/", 1)[-1], s, early.get(name, 0.0))
        for name, s in parts().items()
    ]
    rows += [(f"{name} at", s, None) for name, s in marks().items()]
    if total is not None:
        rows.append(("total", total, None))
    width = max((len(r[0]) for r in rows), default=0)
    lines = [f"{'':<{width}}  {'all':>8}    {'before ' + first:>14}"] if first else []
    for label, s, e in rows:
        end = f"  {e:8.3f} s" if first and e is not None else ""
        lines.append(f"{label:<{width}}  {s:8.3f} s{end}")
    return "\n".join(lines)
