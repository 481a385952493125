"""XLA:CPU flags against the study's cold compile and the bench's run, side by side.

For each set of flags (XLA_FLAGS; the first set, empty, is the baseline) a fresh
process compiles the study's program cold (`compile_time.measure`) and, with `--bench`,
another runs `hgjax bench --quick` (the 6-lane pool's trials/s, compile excluded). The
sets alternate `--repeat` times; medians and the ratio to the baseline are printed.

Usage: python bench/xla_flags.py [--repeat 1] [--bench] [FLAGS ...]
  e.g. python bench/xla_flags.py --bench "--xla_backend_optimization_level=1"
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compile_time  # noqa: E402
import throughput  # noqa: E402

POOL = "lane pool"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--bench", action="store_true", help="also the bench's trials/s")
    ap.add_argument("--sweep", default="sweeps/paper.toml")
    ap.add_argument("flags", nargs="*", help="one XLA_FLAGS string per set")
    args = ap.parse_args()
    sets = ["", *args.flags]
    base_env = os.environ.get("XLA_FLAGS", "")
    got: dict[str, dict[str, list[float]]] = {s: {"compile": [], "pool": []} for s in sets}
    for _ in range(args.repeat):
        for flags in sets:
            os.environ["XLA_FLAGS"] = f"{base_env} {flags}".strip()
            r = compile_time.run_fresh(compile_time.ROOT, args.sweep)
            got[flags]["compile"].append(r["compile_s"])
            line = f"{flags or '(none)':<50} XLA compile {r['compile_s']:6.2f} s"
            line += f" (CPU {r['cpu']['compile_s']:.2f} s)"
            if args.bench:
                rows = throughput.run_bench(compile_time.ROOT, ["--quick"])
                pool = next(v for k, v in rows.items() if POOL in k)
                got[flags]["pool"].append(pool["trials_per_s"])
                line += f"  pool {pool['trials_per_s']:6.1f} trials/s"
                line += f" ({pool['ratio_to_serial']:.1f}x serial)"
            print(line, flush=True)
    os.environ["XLA_FLAGS"] = base_env
    print()
    base = {k: statistics.median(v) for k, v in got[""].items() if v}
    for flags in sets:
        m = {k: statistics.median(v) for k, v in got[flags].items() if v}
        ratio = m["compile"] / base["compile"]
        text = f"{flags or '(none)':<50} compile {m['compile']:6.2f} s ({ratio:.2f})"
        if "pool" in m:
            text += f"  pool {m['pool']:6.1f}/s ({m['pool'] / base['pool']:.2f})"
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
