"""What a fingertip senses at a touch: the surface normal, with optional angular noise
drawn from the trial's own seed, so a trial's noise depends on nothing but its identity."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from hgjax.trial import controller
from hgjax.trial.params import ControllerParams


def sense(key, n, params: ControllerParams):
    """Sensed normals: the true ones (k, 3) turned by Gaussian angular noise of
    `params.noise_rad` (none when 0), renormalised."""
    noisy = n + params.noise_rad * jax.random.normal(key, n.shape, n.dtype)
    return controller.unit_normals(noisy, params.eps)


def noise_key(seed: jnp.ndarray) -> jnp.ndarray:
    """The PRNG key of a trial's sensing noise from its seed words (2,) uint32."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(0), seed[0]), seed[1])


def seed_words(seed) -> np.ndarray:
    """A 64-bit integer seed (or an array of them) as uint32 words (..., 2), low first."""
    seed = np.asarray(seed, np.int64).astype(np.uint64)
    return np.stack([seed & np.uint64(0xFFFFFFFF), seed >> np.uint64(32)], axis=-1).astype(
        np.uint32
    )
