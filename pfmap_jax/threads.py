"""Host-side concurrency: one jitted function over fixed-size chunks of a batch, from threads.

On the CPU backend one call spends much of its time splitting small loop fusions across the
intra-op pool; calls from separate threads (JAX releases the GIL) run side by side
(``results/bench.md``). Each chunk is the same compiled call (the last padded by repeating its
first row), so the results are the same arrays and the function compiles once."""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np


def default_workers() -> int:
    """Threads to use: the CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def pad_rows(tree, n: int):
    """Pad every leaf's leading axis to n rows by repeating row 0. NumPy leaves stay on
    the host (NumPy), anything else becomes a JAX array."""
    def pad(a):
        xp = np if isinstance(a, np.ndarray) else jnp
        a = xp.asarray(a)
        if a.shape[0] == n:
            return a
        return xp.concatenate([a, xp.repeat(a[:1], n - a.shape[0], axis=0)], axis=0)

    return jax.tree.map(pad, tree)


def map_chunks(fn, tree, chunk: int, workers: int | None = None):
    """``fn`` over consecutive ``chunk``-row chunks of ``tree``'s leaves [B, ...], outputs
    concatenated as NumPy [B, ...] in order; ``workers`` threads (None: ``default_workers()``,
    1: this thread)."""
    tree = jax.tree.map(np.asarray, tree)  # once: slicing a device array per chunk would copy it whole
    leaves = jax.tree.leaves(tree)
    if not leaves:
        raise ValueError("map_chunks: empty input tree")
    B = int(np.shape(leaves[0])[0])
    if B == 0:
        raise ValueError("map_chunks: empty batch")
    chunk = max(1, int(chunk))
    bounds = [(lo, min(B, lo + chunk)) for lo in range(0, B, chunk)]

    def run(lo_hi):
        lo, hi = lo_hi
        part = pad_rows(jax.tree.map(lambda a: a[lo:hi], tree), chunk)
        out = fn(part)
        return jax.tree.map(lambda a: np.asarray(a)[: hi - lo], out)

    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or len(bounds) == 1:
        outs = [run(b) for b in bounds]
    else:
        with ThreadPoolExecutor(min(workers, len(bounds))) as pool:
            outs = list(pool.map(run, bounds))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *outs)


def run_split(items: list, work, workers: int | None = None) -> list:
    """``work`` over ``items`` cut into ``workers`` contiguous runs, one per thread; ``work(run)``
    returns one result per item. Returns the results in the order of ``items``."""
    workers = default_workers() if workers is None else max(1, int(workers))
    n = len(items)
    if workers == 1 or n <= 1:
        return list(work(items))
    w = min(workers, n)
    cuts = [round(i * n / w) for i in range(w + 1)]
    runs = [items[a:b] for a, b in zip(cuts[:-1], cuts[1:])]
    with ThreadPoolExecutor(w) as pool:
        parts = list(pool.map(work, runs))
    return [r for part in parts for r in part]

