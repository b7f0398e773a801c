"""Cost-to-go by Bellman-Ford relaxation, for one grid and (under ``jax.vmap``) for a batch.

Two relaxations share one loop (``relax_from_one``: sweeps of ``relax_once`` until no value
changes, at most ``H*W`` sweeps, the count including the last sweep that changed nothing):

* ``distance_to_target``: the cost-to-go to one target cell (0 there, +inf elsewhere at the
  start). Every step costs ``> 0`` (``cost.cell_cost``), so the greedy descent on the
  converged distances (``walk.greedy_descent``) strictly decreases ``dist`` and follows a
  shortest path.
* ``relax_from``: ``pfmap_plus``'s destination is a term of the map (``motion.goal``): the
  relaxation starts from a terminal cost ``T`` on every cell and converges to::

      V(a) = min( T(a), min_d |d| cost[a+d] + V(a+d) )  =  min_e [ path cost(a -> e) + T(e) ]

  (``walk.stopping_descent`` follows it). With ``T`` = 0 at a target and +inf elsewhere it
  is ``distance_to_target`` (tested).

Under ``jax.vmap`` a batch rule computes the same values and sweep counts, bit for bit,
faster (see the comment above ``SUB_BLOCK``); ``relax_batch`` runs a batch of grids from
concurrent threads (host-side).

Shapes: cost [H, W] float32 entering cost per metre (``+inf`` impassable); target_ij [2]
int32; init [H, W] terminal cost; results (value [H, W], sweeps [] int32), with a leading
[B] under ``jax.vmap``.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.path.cost import OFFSETS, neighbour_step_values, step_lengths
from pfmap_jax.threads import default_workers, map_chunks


class _Carry(NamedTuple):
    value: jax.Array  # [H, W]
    changed: jax.Array  # [] bool
    it: jax.Array  # [] int32


def relax_once(dist, cost, cell: float):
    """One Bellman-Ford sweep: ``min(dist, min_d step + dist[nbr])``. -> [H, W]."""
    return jnp.minimum(dist, neighbour_step_values(dist, cost, cell, jnp.inf).min(axis=0))


def relax_from_one(cost, init, cell: float):
    """The single-grid loop: cost [H, W] per metre (+inf impassable), init [H, W] start values
    -> (V [H, W], sweeps [] int32, counting the last one that changed nothing)."""
    h, w = cost.shape

    def body(c: _Carry):
        new = relax_once(c.value, cost, cell)
        return _Carry(new, jnp.any(new != c.value), c.it + 1)

    out = lax.while_loop(lambda c: c.changed & (c.it < h * w), body,
                         _Carry(init.astype(cost.dtype), jnp.array(True), jnp.array(0, jnp.int32)))
    return out.value, out.it


def _target_init(shape, target_ij, dtype):
    """0 at the target cell, +inf elsewhere: [H, W]."""
    i = jnp.arange(shape[0])[:, None]
    j = jnp.arange(shape[1])[None, :]
    return jnp.where((i == target_ij[0]) & (j == target_ij[1]), 0.0, jnp.inf).astype(dtype)


def distance_one(cost, target_ij, cell: float):
    """The single-grid cost-to-go to ``target_ij``: cost [H, W], target_ij [2] -> (dist [H, W],
    iterations []). Plain ``jax.vmap`` of this is what the batch rule is checked against."""
    return relax_from_one(cost, _target_init(cost.shape, target_ij, cost.dtype), cell)


# ---------------------------------------------------------------- batched relaxation
#
# Under ``jax.vmap`` the plain while_loop above runs every grid of the batch until the
# slowest one converges, on a [B, H, W] layout whose minor axis (W = 18) vectorises
# poorly. The batch rule below computes the *same* sweeps (bit for bit: each update is
# ``min(dist, len_d * cost[a+d] + dist[a+d])`` in the same precision, and ``min`` is exact)
# and the *same* per-grid sweep counts, faster:
#
# * grids are sorted by their Chebyshev radius around the target (for ``relax_from``: around
#   the terminal minimum) and relaxed in sub-blocks of ``SUB_BLOCK`` grids, so a sub-block
#   stops with its own slowest grid, not the batch's (``_in_sub_blocks``);
# * a sub-block is laid out [H, W, b] (batch minor: shifts along H and W are plain
#   offsets and the arithmetic vectorises over b) and small enough to stay in cache;
# * ``distance_to_target`` runs two phases. Testing convergence costs about as much as a
#   sweep on this backend, so the first ``n0 = min(radius) - 1`` sweeps of a sub-block run
#   unchecked: with every cost finite, a grid of radius r has cells that are still ``inf``
#   until sweep r, so it cannot have converged before sweep r + 1. After that every sweep is
#   checked per grid, and a grid's count is the first sweep that changed nothing, exactly as
#   in the single-grid loop. Extra sweeps after convergence change nothing (a Jacobi sweep's
#   fixed point is its fixed point), so a sub-block may run on for its slowest grid;
# * the radius bound fails only where impassable cells wall off the far cells. A grid
#   whose first checked sweep already changed nothing may have converged inside the
#   unchecked phase; such grids (if any) are recounted from the start with every sweep
#   checked, so their counts stay exact too;
# * ``relax_from`` checks every sweep: with a terminal cost every passable cell starts
#   finite, so a grid may converge after its first sweep and the bound does not apply.

SUB_BLOCK = 128
# Sub-block size for concurrent calls (``relax_batch``): measured best at 64 when two calls
# share the two cores (one call alone: 128, ``SUB_BLOCK``); see results/bench.md.
_THREADED_SUB_BLOCK = 64


def _min(a, b):
    # where(a < b, a, b) is the min for non-NaN values and compiles to one vector min
    # instruction (jnp.minimum must propagate NaN and costs ~1.5x more). The batch rule
    # only takes this path when every cost is >= 0 (so no NaN can arise).
    return jnp.where(a < b, a, b)


def _sweep_batched(dist, step_straight, step_diag):
    """One Jacobi sweep on [H, W, b]: step_* = ``len * cost`` of every cell, per kind."""
    h, w = dist.shape[:2]
    u = step_straight + dist  # [H, W, b]  value of stepping straight into each cell
    v = step_diag + dist  # [H, W, b]  value of stepping diagonally into each cell
    new = dist
    for di, dj in OFFSETS:
        src = v if (di != 0 and dj != 0) else u
        padded = jnp.pad(src, ((1, 1), (1, 1), (0, 0)), constant_values=jnp.inf)
        new = _min(new, lax.slice(padded, (1 + int(di), 1 + int(dj), 0),
                                         (1 + int(di) + h, 1 + int(dj) + w, dist.shape[2])))
    return new


def _sweeper(cost, cell: float):
    """The sweep of a sub-block: cost [H, W, b] -> ``x -> _sweep_batched(x, ...)``."""
    lengths = step_lengths(cell)
    assert all(float(lengths[d]) == float(lengths[0] if (di != 0 and dj != 0) else lengths[1])
               for d, (di, dj) in enumerate(OFFSETS))
    # The same products as neighbour_step_values (lengths[d] * c_b, rounded on their own).
    # The barrier keeps XLA from fusing them into the adds of a sweep, where LLVM would
    # contract multiply + add into one FMA and round differently from the plain loop.
    step_s, step_d = lax.optimization_barrier((lengths[1] * cost, lengths[0] * cost))
    return lambda x: _sweep_batched(x, step_s, step_d)


def _chebyshev_radius(target_ij, h: int, w: int):
    """Largest Chebyshev distance from the target to a cell. target_ij [b, 2] -> [b] int32."""
    ti, tj = target_ij[:, 0], target_ij[:, 1]
    return jnp.maximum(jnp.maximum(ti, h - 1 - ti), jnp.maximum(tj, w - 1 - tj))


def _checked_sweeps(sweep, x, active, count, n, stop):
    """Sweep while any ``active`` grid changes and ``n < stop``; per grid, ``count`` becomes the
    (1-based) index of its first sweep that changed nothing. x [H, W, b], active/count [b].

    Two sweeps per iteration, each checked (the counts are those of one sweep per
    iteration): half the loop's per-iteration overhead and carry copies on this backend. A
    grid that converged at the first of the two sees a second sweep that changes nothing (a
    sweep's fixed point is its fixed point); a last odd sweep before ``stop`` runs alone."""

    def step(c):
        x, active, count, n = c
        nx = sweep(x)
        changed = jnp.any(nx != x, axis=(0, 1))  # [b]
        return nx, active & changed, jnp.where(active, n + 1, count), n + 1

    def cond(c):
        return jnp.any(c[1]) & (c[3] + 1 < stop)

    c = lax.while_loop(cond, lambda c: step(step(c)), (x, active, count, n))
    return lax.cond(jnp.any(c[1]) & (c[3] < stop), step, lambda c: c, c)


def _distance_block(cost, target_ij, cell: float):
    """Relax b grids to their targets together. cost [H, W, b], target_ij [b, 2] -> (dist [H, W, b],
    it [b])."""
    h, w, b = cost.shape
    sweep = _sweeper(cost, cell)
    i = jnp.arange(h)[:, None, None]
    j = jnp.arange(w)[None, :, None]
    is_t = (i == target_ij[:, 0][None, None]) & (j == target_ij[:, 1][None, None])
    dist0 = jnp.where(is_t, 0.0, jnp.inf).astype(cost.dtype)
    cap = h * w
    n0 = jnp.minimum(jnp.maximum(jnp.min(_chebyshev_radius(target_ij, h, w)) - 1, 0), cap - 1)
    x = lax.fori_loop(0, n0, lambda _, d: sweep(d), dist0)  # unchecked phase
    zero = jnp.zeros(b, jnp.int32)
    dist, active, count, _ = _checked_sweeps(sweep, x, jnp.ones(b, bool), zero, n0, cap)
    # first checked sweep changed nothing: the grid may have converged earlier -> recount
    early = (count == n0 + 1) & (n0 > 0)
    count = lax.cond(
        jnp.any(early),
        lambda c: _checked_sweeps(sweep, dist0, early, c, jnp.array(0, jnp.int32), n0 + 1)[2],
        lambda c: c,
        count,
    )
    # still changing at the H*W cap (cannot happen with positive costs; kept exact anyway)
    it = jnp.where(active, cap, jnp.minimum(count, cap))
    return dist, it.astype(jnp.int32)


def _from_block(cost, init, cell: float):
    """b grids from terminal costs together: cost, init [H, W, b] -> (V [H, W, b], sweeps [b])."""
    h, w, b = cost.shape
    cap = h * w
    value, active, count, _ = _checked_sweeps(_sweeper(cost, cell), init.astype(cost.dtype), jnp.ones(b, bool),
                                              jnp.zeros(b, jnp.int32), jnp.array(0, jnp.int32), cap)
    return value, jnp.where(active, cap, jnp.minimum(count, cap)).astype(jnp.int32)


def _in_sub_blocks(block, radius, cost, second, sub_block: int):
    """``block(cost [H, W, b], second)`` over sub-blocks of the batch sorted by ``radius`` [B]:
    cost [B, H, W], second [B, ...] (a [B, H, W] one is laid out [H, W, b] too) ->
    (values [B, H, W], counts [B]) in the batch's order."""
    B, h, w = cost.shape
    sb = min(sub_block, B)
    n = -(-B // sb)
    order = jnp.argsort(radius)  # similar sweep counts share a sub-block
    pad = n * sb - B
    order = jnp.concatenate([order, jnp.broadcast_to(order[-1:], (pad,))]) if pad else order
    c = cost[order].reshape(n, sb, h, w)
    t = second[order].reshape((n, sb) + second.shape[1:])
    grids = second.ndim == 3

    def one(a):
        # [sb, H, W] <-> [H, W, sb] inside the block: a cache-sized transpose is ~4x
        # cheaper here than one strided transpose of the whole batch
        v, it = block(a[0].transpose(1, 2, 0), a[1].transpose(1, 2, 0) if grids else a[1])
        return v.transpose(2, 0, 1), it

    v, it = lax.map(one, (c, t))
    v = v.reshape(n * sb, h, w)[:B]
    it = it.reshape(n * sb)[:B]
    inv = jnp.zeros(B, order.dtype).at[order[:B]].set(jnp.arange(B, dtype=order.dtype))
    return v[inv], it[inv]


def _distance_batched(cost, target_ij, cell: float, sub_block: int):
    """Batched ``distance_one``: cost [B, H, W], target_ij [B, 2] -> ([B, H, W], [B]). Costs that
    are all >= 0 (every map ``cell_cost`` makes) take the sub-block path; anything else (NaN,
    negative costs, which may not converge within the H*W cap) the plain vmapped loop."""
    h, w = cost.shape[1:]

    def fast(c, t):
        return _in_sub_blocks(lambda a, b: _distance_block(a, b, cell), _chebyshev_radius(t, h, w), c, t, sub_block)

    plain = jax.vmap(lambda c, t: distance_one(c, t, cell))
    return lax.cond(jnp.all(cost >= 0), fast, plain, cost, target_ij)


def _from_batched(cost, init, cell: float, sub_block: int):
    """Batched ``relax_from_one``: cost, init [B, H, W] -> ([B, H, W], [B]). Non-negative costs
    and NaN-free terminal costs take the sub-block path; anything else the plain vmapped loop
    (the fast sweep's min differs from ``jnp.minimum`` only for NaN)."""
    B, h, w = cost.shape

    def fast(c, t):
        flat = jnp.argmin(jnp.where(jnp.isnan(t), jnp.inf, t).reshape(B, -1), axis=1)
        centre = jnp.stack([flat // w, flat % w], axis=1).astype(jnp.int32)
        return _in_sub_blocks(lambda a, b: _from_block(a, b, cell), _chebyshev_radius(centre, h, w), c, t, sub_block)

    plain = jax.vmap(lambda c, t: relax_from_one(c, t, cell))
    return lax.cond(jnp.all(cost >= 0) & ~jnp.any(jnp.isnan(init)), fast, plain, cost, init)


def _with_batch_rule(one, batched):
    """``one(cost, second)`` for one grid, with ``batched(cost [B, H, W], second [B, ...])`` in
    its place under ``jax.vmap`` (unbatched arguments are broadcast first)."""

    @jax.custom_batching.custom_vmap
    def fn(cost, second):
        return one(cost, second)

    @fn.def_vmap
    def _rule(axis_size, in_batched, cost, second):
        if not in_batched[0]:
            cost = jnp.broadcast_to(cost, (axis_size,) + cost.shape)
        if not in_batched[1]:
            second = jnp.broadcast_to(second, (axis_size,) + second.shape)
        return batched(cost, second), (True, True)

    return fn


@functools.lru_cache(maxsize=None)
def _relaxer(kind: str, cell: float, sub_block: int):
    """The relaxation ``kind`` ("target" or "from") for one cell size, with its batch rule."""
    one, batched = (distance_one, _distance_batched) if kind == "target" else (relax_from_one, _from_batched)
    return _with_batch_rule(lambda c, t: one(c, t, cell), lambda c, t: batched(c, t, cell, sub_block))


@functools.partial(jax.jit, static_argnames=("cell", "sub_block"))
def distance_to_target(cost, target_ij, *, cell: float = 0.2, sub_block: int = SUB_BLOCK):
    """Cost-to-go to ``target_ij`` from every cell, by value iteration until convergence.

    cost [H, W] entering cost per metre (``+inf`` impassable), target_ij [2] int.
    Returns (dist [H, W], iterations [] int32): ``dist = +inf`` where the target cannot be
    reached; ``dist[target] = 0``. ``iterations`` counts sweeps including the final one that
    changed nothing (at most ``H*W``). Under ``jax.vmap`` the batch rule computes the same
    distances and counts faster, in sub-blocks of ``sub_block`` grids (a tuning knob only:
    every value gives the same bits).
    """
    return _relaxer("target", float(cell), int(sub_block))(cost, jnp.asarray(target_ij, jnp.int32))


def relax_from(cost, init, *, cell: float = 0.2, sub_block: int = SUB_BLOCK):
    """Cost-to-go with terminal cost ``init`` [H, W] (module docstring). cost [H, W] per metre.
    Returns (V [H, W], sweeps [] int32). Under ``jax.vmap`` the batch rule gives the same bits."""
    return _relaxer("from", float(cell), int(sub_block))(cost, init)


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
