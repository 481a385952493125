"""The program cache's key: every part that changes the program changes the key, a
function outside the traced sources is never keyed, and the key is the same in
another process. (A run that loads its program: tests/test_runner.py.)"""

import ast
import json
import os
import subprocess
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hgjax.host import program, program_cache, warm
from hgjax.host.columns import trial_inputs
from hgjax.host.sweep import expand, parse_sweep
from hgjax.trial import laws
from hgjax.trial.params import ControllerParams
from scenes.scene import build_scene

SWEEP = """
name = "key"
seed = 1
[defaults]
trials = 2
controllers = ["convex", "switching"]
step_sizes_mm = [4]
[[experiment]]
id = "sphere"
objects = ["sphere"]
orientations_deg = []
"""

NOT_TRACED = {
    "hgjax/__init__.py": "lazy re-exports of the public names",
    "hgjax/errors.py": "UserError, raised on the host",
    "hgjax/files.py": "atomic writes and the cache folder",
    "hgjax/profile.py": "wall-clock parts of a run",
    "hgjax/host/__init__.py": "the host layer's package",
    "hgjax/host/program_cache.py": "this cache, whose key is the program's",
}
"""Modules the traced sources import that run on the host only: their text does not
change a program."""


def _imports(path):
    """The hgjax and scenes modules a file imports, as files under the root."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] in ("hgjax", "scenes"):
                for i in range(1, len(parts) + 1):
                    base = program_cache.ROOT.joinpath(*parts[:i])
                    found |= {p for p in (base.with_suffix(".py"), base / "__init__.py")}
    return {p for p in found if p.is_file()}


def test_the_traced_sources_hold_everything_the_trial_imports():
    traced = set(program_cache.traced_files())
    todo = [p for p in traced if p.suffix == ".py"]
    seen = set()
    while todo:
        path = todo.pop()
        if path not in seen:
            seen.add(path)
            todo += _imports(path)
    names = {str(p.relative_to(program_cache.ROOT)) for p in seen - traced}
    assert names <= set(NOT_TRACED), names - set(NOT_TRACED)
    rel = {str(p.relative_to(program_cache.ROOT)) for p in traced}
    assert {"hgjax/trial/rollout.py", "hgjax/names.py", "scenes/hand.xml"} <= rel
    assert "hgjax/analysis/report.py" not in rel


def test_the_sources_digest_follows_every_byte(tmp_path, monkeypatch):
    a, b = tmp_path / "a.py", tmp_path / "b.xml"
    a.write_text("x = 1\n")
    b.write_text("<mujoco/>\n")
    monkeypatch.setattr(program_cache, "ROOT", tmp_path)
    monkeypatch.setattr(program_cache, "traced_files", lambda: (a, b))
    digest = program_cache.sources_digest.__wrapped__
    first = digest()
    b.write_text("<mujoco />\n")
    assert digest() != first
    b.write_text("<mujoco/>\n")
    assert digest() == first


@pytest.fixture(scope="module")
def base():
    """The arguments of a 4-trial program, float32, and its key."""
    with jax.enable_x64(False):
        devices = jax.local_devices()
        model = program.make_model(devices, [build_scene("sphere")])
        yield devices, model, program_cache.key(devices, None, _args(model))


def _args(model, size=4, dtype=np.float32):
    rows = expand(parse_sweep(SWEEP, "key.toml"))
    inputs = trial_inputs(rows, size, dtype=dtype)
    return model, ControllerParams(), inputs, jnp.int32(size)


def _user_update(sensed, state, params):
    return jnp.zeros_like(sensed.x), state


@pytest.mark.parametrize(
    "change",
    [
        "batch",
        "dtype",
        "lanes",
        "clusters",
        "controller order",
        "sources",
        "versions",
        "config",
        "xla flags",
        "device kind",
        "device count",
        "host cpu",
    ],
)
def test_each_part_of_the_key_misses(base, change, monkeypatch):
    devices, model, key = base
    with jax.enable_x64(False):
        args, lanes = _args(model), None
        if change == "batch":
            args = _args(model, size=5)
        elif change == "dtype":
            with jax.enable_x64(True):
                args = _args(model, dtype=np.float64)
                assert program_cache.key(devices, None, args) != key
            return
        elif change == "lanes":
            lanes = 2
        elif change == "clusters":
            args = _args(program.make_model(devices, [build_scene("sphere")], clusters=False))
        elif change == "controller order":
            args = _args(model.with_controllers([laws.switching, laws.convex]))
        elif change == "sources":
            monkeypatch.setattr(program_cache, "sources_digest", lambda: "edited")
        elif change == "versions":
            monkeypatch.setattr(program_cache, "_version", lambda name: "0.0.0")
        elif change == "config":
            with jax.default_matmul_precision("highest"):
                assert program_cache.key(devices, None, args) != key
            return
        elif change == "xla flags":  # how XLA compiles (here: without FMA)
            monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX")
        elif change == "host cpu":  # an executable for its instruction set, not another's
            monkeypatch.setattr(program_cache, "host_cpu", lambda: "another cpu")
        elif change == "device kind":
            client = types.SimpleNamespace(platform_version=devices[0].client.platform_version)
            devices = [types.SimpleNamespace(platform="cpu", device_kind="other", client=client)]
        elif change == "device count":
            devices = devices * 2
        assert program_cache.key(devices, lanes, args) != key


def test_the_same_program_has_the_same_key(base):
    devices, model, key = base
    with jax.enable_x64(False):
        again = program.make_model(devices, [build_scene("sphere")])
        assert program_cache.key(devices, None, _args(again)) == key


def test_a_users_controller_is_not_kept(base):
    devices, model, _ = base
    mine = laws.Controller(laws.convex.init, _user_update, None)
    with jax.enable_x64(False):
        assert program_cache.key(devices, None, _args(model.with_controllers([mine]))) is None
        lam = laws.convex._replace(update=lambda s, state, p: (jnp.zeros_like(s.x), state))
        assert program_cache.key(devices, None, _args(model.with_controllers([lam]))) is None


def test_another_process_computes_the_same_key(base):
    """Nothing of one process (an address, an id) leaks into the key: its parts, one by
    one, as another process computes them."""
    devices, model, _ = base
    code = (
        "import json, jax, tests.test_program_cache as t; "
        "from hgjax.host import program, program_cache; from scenes.scene import build_scene; "
        "d = jax.local_devices(); m = program.make_model(d, [build_scene('sphere')]); "
        "print(json.dumps(program_cache.key_parts(d, None, t._args(m))))"
    )
    root = str(program_cache.ROOT)
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=300
    )
    assert r.returncode == 0, r.stderr
    theirs = json.loads(r.stdout.splitlines()[-1])
    with jax.enable_x64(False):
        mine = program_cache.key_parts(devices, None, _args(model))
    for name in mine:
        assert json.dumps(mine[name]) == json.dumps(theirs[name]), name


def test_a_file_that_does_not_read_is_a_miss(tmp_path, monkeypatch):
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path))
    program_cache.path("k").parent.mkdir(parents=True)
    program_cache.path("k").write_bytes(b"\x10\x00\x00\x00not a program")
    assert program_cache.load("k") is None
    assert program_cache.load("absent") is None


def test_an_executable_that_does_not_load_is_a_miss_and_goes(tmp_path, monkeypatch):
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path))
    path = program_cache.executable_path("k")
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an executable")
    assert program_cache.load_executable("k") is None
    assert not path.exists()
    assert program_cache.load_executable("absent") is None


def test_a_kept_executable_loads_in_another_process_and_computes_the_same(tmp_path):
    """`compile` keeps what XLA compiled; another process loads it and runs it, with no
    trace, lowering or compile, to the same bits. The program calls a LAPACK kernel (a
    Cholesky, as MJX's solver does on the CPU), whose pointers jaxlib sets only when a
    program using it is lowered: loaded without that, it crashed the process."""
    script = """
import sys, jax, jax.numpy as jnp, numpy as np
from hgjax.host import program_cache
x = jnp.linspace(0.0, 1.0, 7, dtype=jnp.float32)
spd = lambda x: jnp.outer(x, x) + jnp.eye(x.shape[0])
f = jax.jit(lambda x: jnp.sin(x) * jnp.cumsum(x) + jnp.linalg.cholesky(spd(x)).sum(0))
if sys.argv[1] == "keep":
    exported = jax.export.export(f)(x)
    compiled = program_cache.compile(exported, [x], "k")
else:
    compiled = program_cache.load_executable("k")
print(np.asarray(compiled(x)).tobytes().hex())
"""
    env = {**os.environ, "HGJAX_CACHE": str(tmp_path)}
    runs = [
        subprocess.run([sys.executable, "-c", script, m], capture_output=True, text=True, env=env)
        for m in ("keep", "load")
    ]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert program_cache.executable_path("k").name in os.listdir(tmp_path / "executables")
    assert runs[0].stdout == runs[1].stdout


def test_the_key_parts_are_plain_data(base):
    devices, model, _ = base
    with jax.enable_x64(False):
        parts = program_cache.key_parts(devices, None, _args(model))
    assert json.loads(json.dumps(parts)) == parts
    assert set(parts) == {
        "sources",
        "versions",
        "config",
        "compiler_options",
        "backend",
        "lanes",
        "structure",
        "arguments",
    }


def test_hgjax_cache_says_where_and_clears_only_its_own(tmp_path, monkeypatch, capsys):
    from hgjax.cli import main

    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path))
    for folder in ("programs", "executables", "xla", "starts"):
        (tmp_path / folder).mkdir()
    kept = [("mesh-a.npz", 10), ("programs/p.jax", 20), ("executables/p.pkl", 40)]
    kept += [("xla/x-cache", 30), ("starts/s.npz", 5)]
    for name, size in kept:
        (tmp_path / name).write_bytes(b"0" * size)
    (tmp_path / "notes.txt").write_text("the user's own")
    assert main(["cache"]) == 0
    said = capsys.readouterr().out
    assert str(tmp_path) in said
    assert [line.split()[-4] for line in said.splitlines()[1:]] == ["1"] * 5
    assert main(["cache", "clear"]) == 0
    assert "removed 5 files" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["notes.txt"]


# The warm start (`warm`): the first chunk's arguments kept beside the program.


def test_the_warm_key_misses_on_each_of_its_parts(monkeypatch):
    devices = jax.local_devices()
    base = warm.key(SWEEP, None, None, devices)
    assert warm.key(SWEEP, None, None, devices) == base
    client = types.SimpleNamespace(platform_version=devices[0].client.platform_version)
    other = [types.SimpleNamespace(platform="cpu", device_kind="other", client=client)]
    changed = {
        "sweep": warm.key(SWEEP.replace("seed = 1", "seed = 2"), None, None, devices),
        "chunk size": warm.key(SWEEP, 3, None, devices),
        "lanes": warm.key(SWEEP, None, 2, devices),
        "device kind": warm.key(SWEEP, None, None, other),
        "device count": warm.key(SWEEP, None, None, devices * 2),
    }
    with jax.enable_x64(not jax.config.jax_enable_x64):
        changed["config"] = warm.key(SWEEP, None, None, devices)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX")
    changed["xla flags"] = warm.key(SWEEP, None, None, devices)
    monkeypatch.undo()
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    changed["cores"] = warm.key(SWEEP, None, None, devices)
    monkeypatch.undo()
    monkeypatch.setattr(warm, "sources_digest", lambda: "edited")
    changed["sources"] = warm.key(SWEEP, None, None, devices)
    monkeypatch.undo()
    seen = {}
    monkeypatch.setattr(program_cache, "_version", lambda name: seen.setdefault(name, "0.0.0"))
    changed["versions"] = warm.key(SWEEP, None, None, devices)
    assert {"trimesh", "scipy", "pandas", "jax", "mujoco-mjx"} <= set(seen)
    assert [name for name, k in changed.items() if k == base] == []


def test_the_warm_sources_are_every_file_of_hgjax_and_scenes(tmp_path, monkeypatch):
    for name in ("hgjax/host/sweep.py", "hgjax/analysis/report.py", "scenes/hand.xml"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("1\n")
    (tmp_path / "hgjax/__pycache__").mkdir()
    (tmp_path / "hgjax/__pycache__/x.pyc").write_bytes(b"\0")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests/test_x.py").write_text("1\n")
    monkeypatch.setattr(program_cache, "ROOT", tmp_path)
    digest = warm.sources_digest.__wrapped__
    first = digest()
    for name in ("hgjax/host/sweep.py", "hgjax/analysis/report.py", "scenes/hand.xml"):
        (tmp_path / name).write_text("2\n")
        assert digest() != first, name
        (tmp_path / name).write_text("1\n")
    (tmp_path / "hgjax/__pycache__/x.pyc").write_bytes(b"\1")
    (tmp_path / "tests/test_x.py").write_text("2\n")
    assert digest() == first


def test_only_built_in_objects_and_controllers_in_one_process_are_kept():
    one, builtin = jax.local_devices()[:1], ["convex", "switching"]
    assert warm.keepable(["sphere", "concave_cube(rim_mm=25)"], builtin, builtin, one, (0, 1))
    assert not warm.keepable(["sphere", "meshes/part.stl"], builtin, builtin, one, (0, 1))
    mine = [*builtin, "mylab.laws:hysteresis"]
    assert not warm.keepable(["sphere"], mine, builtin, one, (0, 1))
    assert warm.keepable(["sphere"], builtin, builtin, one * 2, (0, 1))  # several devices
    assert not warm.keepable(["sphere"], builtin, builtin, one, (0, 2))


class _Program(types.SimpleNamespace):
    key, size, lanes = "p", 4, None


def test_kept_arguments_come_back_as_given(tmp_path, monkeypatch):
    """Arrays with their dtypes and bytes, Python's numbers as the same type and value
    (weakly typed to JAX, as the run passed them)."""
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path))
    model = {"v": np.arange(6, dtype=np.float32).reshape(2, 3), "i": np.int32(3)}
    args = (model, (0.1, 7, True), jnp.asarray([1.5, 2.5], jnp.float32))
    warm.save("k", _Program(), args, model, (5, 8), 2048)
    info, leaves = warm.load("k")
    assert info["program"] == "p" and info["models"] == 2 and info["first"] == [5, 8]
    assert (info["batch"], info["lanes"], info["triangles"]) == (4, None, 2048)
    for got, want in zip(leaves, jax.tree.leaves(args), strict=True):
        if isinstance(want, (float, int, bool)):
            assert type(got) is type(want) and got == want
            assert jax.typeof(got).weak_type == jax.typeof(want).weak_type
        else:
            assert got.dtype == np.asarray(want).dtype
            assert got.tobytes() == np.asarray(want).tobytes()


def test_weak_arrays_are_not_kept_and_a_bad_file_is_a_miss(tmp_path, monkeypatch):
    monkeypatch.setenv("HGJAX_CACHE", str(tmp_path))
    weak = jnp.asarray(1.0) + 1  # a weakly typed array would come back strong
    assert jax.typeof(weak).weak_type
    warm.save("w", _Program(), (np.zeros(2), weak), np.zeros(2), (0, 1), 8)
    assert not warm.path("w").exists() and warm.load("w") is None
    warm.path("bad").parent.mkdir(parents=True)
    warm.path("bad").write_bytes(b"PK\x03\x04 not an archive")
    assert warm.load("bad") is None


def test_no_warm_start_into_a_directory_with_finished_chunks(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP)
    (tmp_path / "run/chunks").mkdir(parents=True)
    (tmp_path / "run/chunks/0000000-0000003.parquet").write_bytes(b"")
    assert warm.start(sweep, None, None, tmp_path / "run") is None
    (tmp_path / "file").write_text("")
    assert warm.start(sweep, None, None, tmp_path / "file") is None
    assert warm.start(tmp_path / "absent.toml", None, None, tmp_path / "new") is None


def test_the_gpu_compiler_options_are_xlas():
    """The options a GPU's program compiles with name options this XLA has (an unknown
    one fails the compile; the CPU compiler takes a GPU's options and ignores them);
    other platforms get none."""
    options = program_cache.compiler_options("gpu")
    assert options and program_cache.compiler_options("cuda") == options
    assert program_cache.compiler_options("cpu") is None
    lowered = jax.jit(lambda x: x * 2).lower(np.float32(1))
    assert float(lowered.compile(options)(np.float32(3))) == 6
    with pytest.raises(Exception, match="no_such_option"):
        lowered.compile({"xla_gpu_no_such_option": 0})
