"""Brute-force top-k (mode ``exact``) and the two helpers every matching kernel shares.

``exact_kernel`` scores every structure by ``|q|^2 + |a|^2 - 2 q.a`` in fixed-size database
chunks (``lax.scan`` with a ``lax.top_k`` merge) and re-scores the k winners by explicit
differences (``finish``). Ties: the lower database index wins (``pruned`` relies on it)."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.matching.similarity import res_direct


def merge(best_d, best_i, d, i, k):
    """Keep the k smallest of (best, new): [Bq, k] + [Bq, c] -> [Bq, k] (best first on ties)."""
    cat_d = jnp.concatenate([best_d, d], axis=1)
    cat_i = jnp.concatenate([best_i, i], axis=1)
    neg, sel = jax.lax.top_k(-cat_d, k)
    return -neg, jnp.take_along_axis(cat_i, sel, axis=1)


def finish(q, desc, best_i, k):
    """Re-score the winners by explicit differences and sort them: -> idx, res [Bq, k]."""
    ok = best_i >= 0
    res = jnp.where(ok, res_direct(q[:, None, :], desc[jnp.maximum(best_i, 0)]), jnp.inf)
    order = jnp.argsort(res, axis=1, stable=True)
    return jnp.take_along_axis(best_i, order, axis=1), jnp.take_along_axis(res, order, axis=1)


finish_jit = cached_jit(finish, static_argnames="k")


@cached_jit(static_argnames=("k", "db_chunk"))
def exact_kernel(q, desc, *, k: int, db_chunk: int):
    """Brute-force top-k of q [Bq, D] over desc [N, D], scanning chunks of db_chunk."""
    N, D = desc.shape
    C = -(-N // db_chunk)
    a = jnp.pad(desc, ((0, C * db_chunk - N), (0, 0))).reshape(C, db_chunk, D)
    ok = (jnp.arange(C * db_chunk) < N).reshape(C, db_chunk)
    qq = jnp.sum(q * q, axis=-1)
    kc = min(k, db_chunk)

    def step(carry, xs):
        a_c, ok_c, base = xs
        d = qq[:, None] + jnp.sum(a_c * a_c, axis=-1)[None] - 2.0 * (q @ a_c.T)  # [Bq, c]
        d = jnp.where(ok_c[None], jnp.maximum(d, 0.0), jnp.inf)
        neg, ii = jax.lax.top_k(-d, kc)
        ii = jnp.where(jnp.isfinite(neg), ii + base, -1)
        return merge(*carry, -neg, ii, k), None

    Bq = q.shape[0]
    init = (jnp.full((Bq, k), jnp.inf, q.dtype), jnp.full((Bq, k), -1, jnp.int32))
    (_, best_i), _ = jax.lax.scan(step, init, (a, ok, jnp.arange(C, dtype=jnp.int32) * db_chunk))
    return finish(q, desc, best_i, k)
