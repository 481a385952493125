"""How XLA compiles the trial's programs: the options every one of them is compiled with.

A run's program (`hgjax.host.program`), its replays (`rollout.traced`: the pictures, the
records, `hgjax show`) and the bench's all compile with `OPTIONS`
(`jax.jit(..., compiler_options=OPTIONS)`), so that a replay rounds as its run did and
ends as it did.
"""

from __future__ import annotations

OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA:CPU's loop emitters for fused kernels, not its MLIR fusion emitters (jaxlib 0.10's
default): on the 2-core CPU the study's program compiled in about 0.7 of the time and
its trials ran no slower (PERFORMANCE.md v24). The two round some floats differently,
so some trials' last bits differ, and through the searches' chaos about 0.7% of the
study's trials end otherwise; its statistics moved by as little. GPUs compile with
other emitters and read no `xla_cpu_` option."""
