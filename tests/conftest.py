"""Numerics pinned for every test, the diffrax way.

float64 is enabled at import, before any test module builds an array, so the
NumPy-equivalence tests compare two float64 computations. Code under test passes
explicit dtypes, so a float32 pass still runs in float32: cast the inputs.
"""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def float32_and_cache(tmp_path_factory):
    """For a module that runs sweeps (`pytestmark = pytest.mark.usefixtures(...)`): the
    runner's float32 programs, compiled once into a compilation cache of the module's
    own, which the subprocesses it starts share (`HGJAX_CACHE`)."""
    cache = tmp_path_factory.mktemp("cache")
    old = os.environ.get("HGJAX_CACHE")
    os.environ["HGJAX_CACHE"] = str(cache)
    with jax.enable_x64(False):
        yield cache
    if old is None:
        del os.environ["HGJAX_CACHE"]
    else:
        os.environ["HGJAX_CACHE"] = old


def assert_tree_close(a, b, name: str = "tree", rtol: float = 0.0, atol: float = 0.0) -> None:
    """Compare two pytrees (or arrays) leaf by leaf and name the leaf that differs.

    Like MJX's `_assert_eq`: the message says which field failed, by how much, and
    where. Leaves are compared as float64 (bools and ints exactly when both
    tolerances are zero). The two trees must have the same structure.

    Args:
      a: actual pytree.
      b: expected pytree.
      name: prefix for the failing leaf's path in the message.
      rtol: relative tolerance, |a − b| ≤ atol + rtol |b|.
      atol: absolute tolerance.
    """
    leaves_a, tree_a = jax.tree_util.tree_flatten_with_path(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten_with_path(b)
    if tree_a != tree_b:
        raise AssertionError(f"{name}: tree structures differ:\n  {tree_a}\n  {tree_b}")
    for (path, la), (_, lb) in zip(leaves_a, leaves_b, strict=True):
        leaf = name + jax.tree_util.keystr(path)
        xa = np.asarray(la)
        xb = np.asarray(lb)
        if xa.shape != xb.shape:
            raise AssertionError(f"{leaf}: shapes differ, {xa.shape} vs {xb.shape}")
        if not np.all(np.isfinite(xa.astype(float))):
            raise AssertionError(f"{leaf}: not finite:\n{xa}")
        xa = xa.astype(np.float64)
        xb = xb.astype(np.float64)
        err = np.abs(xa - xb)
        bad = err > atol + rtol * np.abs(xb)
        if np.any(bad):
            where = np.argwhere(bad)[0] if xa.ndim else ()
            raise AssertionError(
                f"{leaf}: max |diff| {err.max():.3e} (atol {atol:.1e}, rtol {rtol:.1e}); "
                f"first bad index {tuple(int(i) for i in where)}:\n"
                f"  actual   {xa}\n  expected {xb}"
            )
