"""Small argument checks shared by the sample metrics (``distribution``, ``collisions``,
``categories``): one-line ``DataError`` messages, floats kept in their dtype."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfmap_jax.errors import DataError


def as_float(x) -> jax.Array:
    """x as a JAX array, integers cast to float32 (floats keep their dtype)."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.float32)


def need(cond: bool, what: str) -> None:
    """Raise ``DataError(what)`` unless ``cond``."""
    if not cond:
        raise DataError(what)


def check_xy(x, ndim: int, name: str, shape: str) -> None:
    """``x`` has ``ndim`` axes and a last axis of 2 (x, y), else a one-line error naming ``shape``."""
    need(x.ndim == ndim and x.shape[-1] == 2, f"{name}: expected shape {shape}, got {tuple(x.shape)}")
