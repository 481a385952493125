"""Compiled programs kept on disk, so that a rerun starts its trials without tracing,
lowering or compiling.

JAX's persistent compilation cache (`cache_dir()/xla`) skips XLA's compile of a program
it has seen, but a process still traces and lowers the program before it can look it up
(on the 2-core CPU about 3 s of the study's program). This cache keeps, one file each
per `key`, the lowered program itself (`jax.export`, serialised, under
`cache_dir()/programs`) and its executable (`jax.experimental.serialize_executable`,
under `cache_dir()/executables`). A process that finds the executable loads it and
runs; one that finds only the program (its executable was never kept, or does not
load) lowers the small call around it and compiles that, which the compilation cache
may serve. An executable is kept only when XLA compiled it in this process: one the
compilation cache served cannot be serialised again in a form that loads ("Function
... not found"), so `compile` keeps none then.

A wrong hit would run another program on the same arguments and give silently wrong
results, so the key holds everything that changes the program (`key_parts`), and a
program whose static fields hold something the key cannot name for certain — a
function defined outside hgjax's traced sources, such as a user's controller — is not
kept at all (`key` is None): it is traced every time, and only XLA's compile is cached.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import importlib.metadata
import json
import os
import pickle
import platform
import sys
import types
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import serialize_executable

from hgjax import profile
from hgjax.files import atomic_write, cache_dir

PROGRAMS = "programs"
"""The kept programs' folder under `cache_dir()`."""
EXECUTABLES = "executables"
"""The kept executables' folder under `cache_dir()`."""
CACHE_HITS = "/jax/compilation_cache/cache_hits"
"""The event JAX records when its compilation cache serves a compile."""
LAPACK = b"lapack_"
"""What the name of every custom call to jaxlib's LAPACK kernels begins with, as it
stands in a serialised program (`jax.export`'s StableHLO bytecode)."""
PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy")
"""The installed packages whose versions are part of the key: they trace and lower the
program (numpy computes constants the trace folds in)."""
CONFIG = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_numpy_dtype_promotion",
    "jax_use_shardy_partitioner",
)
"""JAX settings that change what a traced program computes or how it is lowered."""
ROOT = Path(__file__).resolve().parents[2]
"""Where the packages `hgjax` and `scenes` lie (the repository, or site-packages)."""
TRACED = ("hgjax/trial", "hgjax/names.py", "hgjax/host/program.py", "scenes")
"""hgjax's traced sources, folders and files under the package root: the trial, the
vocabulary and the scene constants it reads (`scenes/hand.xml`'s links and joint limits
trace into constants), and the batch function around it. Every module of hgjax they
import is here too, but for a few that run on the host only (tests/test_program_cache.py
checks it)."""


def files_under(names) -> tuple[Path, ...]:
    """The files of `names` (folders and files under the package root), sorted, Python
    caches left out."""
    files = []
    for name in names:
        where = ROOT / name
        found = where.rglob("*") if where.is_dir() else [where]
        files += [f for f in found if f.is_file() and "__pycache__" not in f.parts]
    return tuple(sorted(files))


def digest_of(files) -> str:
    """sha256 of `files`, names (relative to the package root) and contents."""
    digest = hashlib.sha256()
    for path in files:
        digest.update(f"{path.relative_to(ROOT)}\n".encode())
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


@functools.cache
def traced_files() -> tuple[Path, ...]:
    """The files of `TRACED`."""
    return files_under(TRACED)


@functools.cache
def sources_digest() -> str:
    """sha256 of `traced_files`, names and contents."""
    return digest_of(traced_files())


class Unkeyable(Exception):
    """A static field the key cannot name for certain (e.g. a user's function)."""


def _static(x, sources: frozenset[str]):
    """A JSON-ready, process-independent description of a treedef's static data."""
    if x is None or isinstance(x, (bool, int, float, str)) and not isinstance(x, enum.Enum):
        return [type(x).__name__, repr(x)]
    if isinstance(x, enum.Enum):
        return [f"{type(x).__module__}.{type(x).__qualname__}", repr(x)]
    if isinstance(x, bytes):
        return ["bytes", x.hex()]
    if isinstance(x, np.generic):
        return [str(x.dtype), repr(x.item())]
    if isinstance(x, np.ndarray):
        data = hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()
        return ["ndarray", str(x.dtype), list(x.shape), data]
    if isinstance(getattr(x, "array", None), np.ndarray):  # MJX's hashable static arrays
        return _static(x.array, sources)
    if isinstance(x, (tuple, list)):
        kind = f"{type(x).__module__}.{type(x).__qualname__}"  # a NamedTuple's own name
        return [kind, [_static(v, sources) for v in x]]
    if isinstance(x, dict):
        return ["dict", [[_static(k, sources), _static(v, sources)] for k, v in x.items()]]
    if isinstance(x, types.FunctionType):
        module = sys.modules.get(x.__module__)
        file = getattr(module, "__file__", None)
        if file is None or str(Path(file).resolve()) not in sources or "<" in x.__qualname__:
            raise Unkeyable(f"{x.__module__}.{x.__qualname__}")
        return ["function", f"{x.__module__}:{x.__qualname__}"]
    raise Unkeyable(type(x).__qualname__)


def structure(tree, sources: frozenset[str]):
    """The treedef `tree` as nested lists of node types and static data (`_static`)."""
    if jax.tree_util.treedef_is_leaf(tree):
        return "*"
    kind, aux = tree.node_data()
    children = [structure(c, sources) for c in tree.children()]
    return [f"{kind.__module__}.{kind.__qualname__}", _static(aux, sources), children]


def key_parts(devices, lanes: int | None, args) -> dict:
    """Everything that changes the compiled program of `args` on `devices`.

    Raises:
      Unkeyable: the arguments' static fields hold something not in the traced sources.
    """
    sources = frozenset(str(p) for p in traced_files())
    leaves, tree = jax.tree.flatten(args)
    return {
        "sources": sources_digest(),
        "versions": versions(PACKAGES),
        "config": config(),
        "compiler_options": compiler_options(devices[0].platform),
        "backend": backend(devices),
        "lanes": lanes,
        "structure": structure(tree, sources),
        "arguments": [_aval(leaf) for leaf in leaves],
    }


def key(devices, lanes: int | None, args) -> str | None:
    """The cache key of the program of `args` (`key_parts`, hashed), or None when it is
    not to be kept (a static field outside the traced sources, e.g. a user's controller)."""
    try:
        parts = key_parts(devices, lanes, args)
    except Unkeyable:
        return None
    return hashed(parts)


def versions(packages) -> dict[str, str]:
    """The installed versions of `packages` (distribution names), and Python's."""
    return {name: _version(name) for name in packages} | {"python": sys.version}


GPU_PLATFORMS = ("gpu", "cuda", "rocm")
"""A GPU's platform as a device names it ("gpu") and as an export does (`cuda`, `rocm`)."""


def compiler_options(platform: str) -> dict[str, int] | None:
    """XLA's options for compiling a trial program on `platform` (a device's or an
    export's name for it). On a GPU, no autotuning (`xla_gpu_autotune_level` 0): XLA
    then takes its heuristics' kernels for the program's few dots at once; on an H100
    the study compiled in 2.89 s against 3.23-3.40 and its trials ran as fast (v26)."""
    return {"xla_gpu_autotune_level": 0} if platform in GPU_PLATFORMS else None


def config() -> dict[str, str]:
    """JAX's settings of `CONFIG`, as text, and the XLA flags the process was given
    (`XLA_FLAGS`: they change how XLA compiles)."""
    settings = {name: str(getattr(jax.config, name)) for name in CONFIG}
    return settings | {"XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}


def backend(devices) -> dict:
    """What of `devices` (and of the processes beside this one) a program is made for;
    on the CPU also the host's instruction set (`host_cpu`): XLA:CPU compiles for the
    features of the CPU it runs on, and a kept executable must not be loaded on another
    (a cache folder shared by machines of different CPUs)."""
    parts = {
        "platform": devices[0].platform,
        "platform_version": devices[0].client.platform_version,
        "devices": [d.device_kind for d in devices],
        "processes": jax.process_count(),
    }
    if devices[0].platform == "cpu":
        parts["host_cpu"] = host_cpu()
    return parts


@functools.cache
def host_cpu() -> str:
    """The host CPU's model and feature flags (Linux's /proc/cpuinfo), else its machine
    and processor as Python sees them."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return f"{platform.machine()} {platform.processor()}"
    first = info.split("\n\n")[0].splitlines()
    keep = ("vendor_id", "model name", "flags", "Features", "CPU implementer", "CPU part")
    lines = [line for line in first if line.split(":")[0].strip() in keep]
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()[:16]


def hashed(parts: dict) -> str:
    """sha256 of `parts` as sorted JSON."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "none"


def _aval(leaf) -> list:
    aval = jax.typeof(leaf)
    return [str(aval.dtype), list(aval.shape), bool(aval.weak_type)]


def path(key: str) -> Path:
    return cache_dir() / PROGRAMS / f"{key}.jax"


def load(key: str) -> jax.export.Exported | None:
    """The program kept under `key`, or None when there is none or it does not read
    (then it is made again and overwritten)."""
    try:
        blob = path(key).read_bytes()
    except OSError:
        return None
    try:
        return jax.export.deserialize(bytearray(blob))
    except Exception:  # a truncated or foreign file fails in any of flatbuffers' ways
        return None


def save(key: str, exported: jax.export.Exported) -> jax.export.Exported:
    """Keep `exported` under `key` (a cache that cannot be written only costs time).
    Returns it as a later process will load it, so that this one lowers and compiles
    the very program that process will, and fills the compilation cache for it."""
    blob = exported.serialize()
    try:
        path(key).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path(key), lambda tmp: tmp.write_bytes(blob))
    except OSError as exc:
        warnings.warn(f"hgjax: cannot write program cache {path(key)}: {exc}", stacklevel=2)
    return jax.export.deserialize(blob)


def enable_compilation_cache() -> None:
    """Keep compiled programs on disk (`cache_dir()/xla`): a rerun or a resumed run of
    the same shapes loads its program instead of compiling it again."""
    jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def compile(
    exported: jax.export.Exported, leaves, key: str | None = None, compiling=None
) -> jax.stages.Compiled:
    """The executable of `exported` for flat arguments like `leaves`: the call around it
    lowered ("lower"), then XLA's compile ("compile"), which the compilation cache
    serves when it holds that program (`enable_compilation_cache`). With `key`, an
    executable XLA compiled here (not one the cache served) is kept under it for
    `load_executable`. XLA compiles with `compiler_options` for the export's platform;
    `compiling`, if given, is called just before."""
    with profile.part("lower"):
        lowered = jax.jit(exported.call).trace(*leaves).lower()
    options = compiler_options(exported.platforms[0])
    if compiling is not None:
        compiling()
    hits = []

    def heard(event: str, **kwargs) -> None:
        if event == CACHE_HITS:
            hits.append(event)

    jax.monitoring.register_event_listener(heard)
    try:
        with profile.part("compile"):
            compiled = lowered.compile(options)
    finally:
        jax.monitoring.unregister_event_listener(heard)
    if key is not None and not hits:
        with profile.part("compile"):
            save_executable(key, compiled, LAPACK in exported.mlir_module_serialized)
    return compiled


def load_compiled(key: str, leaves) -> jax.stages.Compiled | None:
    """The executable of what is kept under `key`, for flat arguments like `leaves`: the
    kept executable where it loads, else the kept program ("trace": its load) compiled
    here (`compile`, which keeps its executable where XLA compiled it); None when
    neither is kept."""
    compiled = load_executable(key)
    if compiled is not None:
        return compiled
    with profile.part("trace"):
        exported = load(key)
    return None if exported is None else compile(exported, leaves, key)


def placed(compiled: jax.stages.Compiled, leaves) -> list:
    """The flat arguments `leaves` on the devices where `compiled` reads them (each array
    as its input sharding says: replicated, or split over the trials); Python scalars
    stay as they are, weakly typed as the program was traced with them."""
    shardings = compiled.input_shardings[0]
    return [
        leaf if scalar(leaf) else jax.device_put(leaf, sharding)
        for leaf, sharding in zip(leaves, shardings, strict=True)
    ]


SCALARS = {"float": float, "int": int, "bool": bool}
"""Python's scalars among a program's arguments (the controllers' parameters): weakly
typed to JAX, passed as they are (`placed`) and kept as their values (`warm.save`)."""


def scalar(x) -> bool:
    """Whether an argument is one of Python's scalars (`SCALARS`)."""
    return type(x) in SCALARS.values()


def executable_path(key: str) -> Path:
    return cache_dir() / EXECUTABLES / f"{key}.pkl"


def save_executable(key: str, compiled: jax.stages.Compiled, lapack: bool = True) -> None:
    """Keep `compiled` (which XLA compiled in this process) under `key`, and whether it
    calls jaxlib's LAPACK kernels (`lapack`: `load_executable` readies them first); a
    cache that cannot be written, or an executable that cannot be serialised, only
    costs time."""
    try:
        blob = pickle.dumps((*serialize_executable.serialize(compiled), lapack))
    except Exception as exc:  # a backend without serialisation, say
        warnings.warn(f"hgjax: cannot keep the executable: {exc}", stacklevel=2)
        return
    try:
        executable_path(key).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(executable_path(key), lambda tmp: tmp.write_bytes(blob))
    except OSError as exc:
        warnings.warn(f"hgjax: cannot write {executable_path(key)}: {exc}", stacklevel=2)


def load_executable(key: str) -> jax.stages.Compiled | None:
    """The executable kept under `key` ("compile": its load), or None when there is none
    or it does not load (then the program is compiled again and its executable kept)."""
    try:
        blob = executable_path(key).read_bytes()
    except OSError:
        return None
    with profile.part("compile"):
        try:
            serialized, in_tree, out_tree, lapack = pickle.loads(blob)
            if lapack:
                lapack_ready()
            return serialize_executable.deserialize_and_load(serialized, in_tree, out_tree)
        except Exception:  # truncated, foreign, or of a runtime that does not load it
            executable_path(key).unlink(missing_ok=True)
            return None


@functools.cache
def lapack_ready() -> None:
    """Set jaxlib's LAPACK kernels up on the CPU, as lowering a program that calls one
    does (and `jax.export` does for every call on the CPU): an executable loaded without
    a lowering would call them through null pointers and crash the process (MJX's
    solver is a Cholesky). Lowers a 2×2 Cholesky for the CPU, which sets them up (about
    0.2 s: SciPy's BLAS and LAPACK, where jaxlib takes their pointers from)."""
    eye = np.eye(2, dtype=np.float32)
    jax.jit(jnp.linalg.cholesky).trace(eye).lower(lowering_platforms=("cpu",))
