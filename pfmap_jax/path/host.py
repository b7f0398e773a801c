"""Host API of the relaxation: ``relax_batch``, a batch of grids on every CPU. Host-side.

Not for jitted code (inside ``jax.jit`` use ``relax.distance_to_target`` under
``jax.vmap``): this cuts the batch into chunks run from concurrent threads by
``threads.map_chunks`` (see there for why that is faster on the CPU backend).
"""
from __future__ import annotations

import functools

import jax
import numpy as np

from pfmap_jax.path.relax import SUB_BLOCK, distance_to_target
from pfmap_jax.threads import default_workers, map_chunks

# Sub-block size for concurrent calls: measured best at 64 when two calls share the two
# cores (one call alone: 128, ``relax.SUB_BLOCK``); see results/bench.md.
_THREADED_SUB_BLOCK = 64


@functools.lru_cache(maxsize=None)
def _batched_distances(cell: float, sub_block: int):
    return jax.jit(jax.vmap(lambda c, t: distance_to_target(c, t, cell=cell, sub_block=sub_block)))


def relax_batch(cost, target_ij, *, cell: float = 0.2, workers: int | None = None, chunk: int | None = None,
                sub_block: int | None = None):
    """Host-side batched ``distance_to_target`` on every CPU: (dist [B, H, W], iterations [B]) NumPy.

    cost [B, H, W], target_ij [B, 2]. The batch is cut into chunks of ``chunk`` rows
    (default: one per worker) run by ``workers`` threads (default: every CPU), each a call
    of the same jitted vmapped relaxation, so the results equal ``jax.vmap(distance_to_target)``
    bit for bit. Use it from host code; inside a jitted function use ``distance_to_target``
    under ``jax.vmap`` (one call, one thread pool; see ``pfmap_jax.threads`` for why
    concurrent calls are faster on the CPU). ``sub_block``: that of ``distance_to_target``
    (default: 64 with several workers, 128 with one).
    """
    B = int(np.shape(cost)[0])
    workers = default_workers() if workers is None else max(1, int(workers))
    chunk = -(-B // workers) if chunk is None else int(chunk)
    if sub_block is None:
        sub_block = _THREADED_SUB_BLOCK if workers > 1 else SUB_BLOCK
    fn = _batched_distances(float(cell), int(sub_block))
    return map_chunks(lambda a: fn(*a), (np.asarray(cost, np.float32), np.asarray(target_ij, np.int32)), chunk, workers)
