"""Where XLA:CPU's compile of the study's program goes: its own trace events, summed.

Compiles the program `hgjax run SWEEP` compiles (`compile_time.measure`, in this process,
with an empty persistent cache) under `jax.profiler`, with XLA:CPU's trace events on
(`--xla_cpu_enable_xprof_traceme`), and prints the compiler's events summed by name and
thread, largest first: the HLO passes, the thunk emitter, each fusion's MLIR emitter
(`FusionCompiler::Compile`, on the codegen threads) and LLVM's machine code
(`JitCompiler::Compile`). Python's own frames (the trace and lowering) are left out;
`compile_time.py` times those. The profiler slows the compile a little. Last, the fused
kernels' MLIR emitters: how many, and a least-squares fit of each one's time to a
fixed cost and a cost per op (their `op_count`): what a kernel fewer saves.

Usage: python bench/xla_compile_split.py [--sweep sweeps/paper.toml] [--top 25]
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="sweeps/paper.toml")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    flag = "--xla_cpu_enable_xprof_traceme=true"
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()
    with tempfile.TemporaryDirectory(prefix="hgjax-split-") as tmp:
        os.environ["HGJAX_CACHE"] = str(Path(tmp) / "cache")
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
        import compile_time  # noqa: E402

        from hgjax.host import cores

        cores.every_core()  # the command's devices, before JAX's import below
        import jax
        from jax.profiler import ProfileData

        jax.profiler.start_trace(str(Path(tmp) / "trace"))
        measured = compile_time.measure(args.sweep)
        jax.profiler.stop_trace()
        (path,) = glob.glob(str(Path(tmp) / "trace" / "**" / "*.xplane.pb"), recursive=True)
        data = ProfileData.from_file(path)
    total, count = collections.Counter(), collections.Counter()
    kernels = []  # (seconds, ops) of each fused kernel's emitter
    for plane in data.planes:
        for line in plane.lines:
            thread = line.name.split("/")[0]
            for event in line.events:
                if event.name.startswith("$"):  # Python's frames
                    continue
                total[thread, event.name] += event.duration_ns / 1e9
                count[thread, event.name] += 1
                stats = dict(event.stats)
                if event.name == "FusionCompiler::Compile" and "op_count" in stats:
                    kernels.append((event.duration_ns / 1e9, int(stats["op_count"])))
    print(
        f"{args.sweep}: XLA compile {measured['compile_s']:.2f} s wall "
        f"({measured['cpu']['compile_s']:.2f} s CPU), {measured['hlo_ops']} ops, "
        f"{measured['device']}"
    )
    print(f"{'seconds':>8} {'events':>7}  {'thread':<28} event")
    for (thread, name), seconds in total.most_common(args.top):
        print(f"{seconds:8.3f} {count[thread, name]:7d}  {thread[:28]:<28} {name[:90]}")
    if len(kernels) > 1:
        import numpy as np

        seconds, ops = np.array(kernels).T
        (fixed, per_op), *_ = np.linalg.lstsq(np.c_[np.ones_like(ops), ops], seconds, rcond=None)
        print(
            f"fused kernels' emitters: {len(kernels)} kernels, {seconds.sum():.2f} s, "
            f"{int(ops.sum())} ops; fit: {1e3 * fixed:.1f} ms a kernel"
            f" + {1e6 * per_op:.0f} us an op"
        )


if __name__ == "__main__":
    main()
