"""Host-side concurrency: one jitted function over fixed-size chunks of a batch, from threads.

Why: on the CPU backend a single call spends much of its time splitting each small loop
fusion of the relaxation across the intra-op thread pool and waiting for it. Independent
calls issued from separate Python threads (JAX releases the GIL while a computation runs)
run side by side instead. Measured on the 2-core CI machine (``results/bench.md``): the
batched relaxation of 4096 queries in two concurrent halves takes well under the time of
one call on all 4096. The results are the same arrays: each chunk is computed by the same
compiled function, and chunks never interact.

Every chunk has the same static shape (the last one is padded by repeating its first row,
then cut), so the function compiles once.
"""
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
    """``fn`` over consecutive chunks of the leading axis of ``tree``; outputs concatenated.

    fn: a function of one pytree of arrays with leading axis ``chunk`` returning a pytree
    of arrays with leading axis ``chunk`` (typically jitted). tree: leaves [B, ...].
    Every call sees exactly ``chunk`` rows (a batch smaller than ``chunk`` is padded up to
    it), so a jitted ``fn`` compiles once whatever B is. Returns NumPy leaves [B, ...] in
    input order. ``workers`` threads call ``fn`` concurrently (``None``:
    ``default_workers()``; 1: a plain loop on this thread).
    """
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
    """``work`` over ``items`` (a list) cut into ``workers`` contiguous runs, one per thread.

    ``work(run)`` takes a list of items and returns one result per item, in order (a
    typical ``work`` dispatches a jitted call per item before reading any back, so a
    thread keeps its own calls in flight). Returns every result in the order of ``items``.
    Each result is computed exactly as on one thread; only which thread calls is chosen.
    """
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

