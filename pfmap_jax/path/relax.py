"""Cost-to-go by Bellman-Ford relaxation (``distance_to_target``) and its batch rule.

``distance_to_target`` is value iteration on shifted arrays, written for ONE grid: run
with ``lax.while_loop`` until no value changes (bounded by ``H*W`` sweeps). Because every
step costs ``> 0`` (``cost.cell_cost``), greedy descent on the converged distances
(``walk.extract_path``) strictly decreases ``dist`` and follows a shortest path.

Under ``jax.vmap`` a custom batch rule (``with_batch_rule``, shared with ``sweeping``)
computes the same distances and sweep counts, bit for bit, faster (see the comment above
``SUB_BLOCK``).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.path.cost import OFFSETS, neighbour_step_values, step_lengths

def _target_mask(shape, target_ij):
    i = jnp.arange(shape[0])[:, None]
    j = jnp.arange(shape[1])[None, :]
    return (i == target_ij[0]) & (j == target_ij[1])  # [H, W]


class _RelaxCarry(NamedTuple):
    dist: jax.Array  # [H, W]
    changed: jax.Array  # [] bool
    it: jax.Array  # [] int32


def relax_once(dist, cost, cell: float):
    """One Bellman-Ford sweep: ``min(dist, min_d step + dist[nbr])``. -> [H, W]."""
    return jnp.minimum(dist, neighbour_step_values(dist, cost, cell, jnp.inf).min(axis=0))


def distance_one(cost, target_ij, cell: float):
    """The single-grid value iteration (the definition; see ``distance_to_target``).

    cost [H, W], target_ij [2] -> (dist [H, W], iterations []). Plain ``jax.vmap`` of this
    is the reference the batch rule is checked against, bit for bit.
    """
    h, w = cost.shape
    is_t = _target_mask(cost.shape, target_ij)
    dist0 = jnp.where(is_t, 0.0, jnp.inf).astype(cost.dtype)

    def cond(c: _RelaxCarry):
        return c.changed & (c.it < h * w)

    def body(c: _RelaxCarry):
        new = relax_once(c.dist, cost, cell)
        return _RelaxCarry(new, jnp.any(new != c.dist), c.it + 1)

    out = lax.while_loop(cond, body, _RelaxCarry(dist0, jnp.array(True), jnp.array(0, jnp.int32)))
    return out.dist, out.it


# ---------------------------------------------------------------- batched relaxation
#
# Under ``jax.vmap`` the plain while_loop above runs every grid of the batch until the
# slowest one converges, on a [B, H, W] layout whose minor axis (W = 18) vectorises
# poorly. The batch rule below computes the *same* sweeps (bit for bit: each update is
# ``min(dist, len_d * cost[a+d] + dist[a+d])`` in the same precision, and ``min`` is exact)
# and the *same* per-grid sweep counts, faster:
#
# * grids are sorted by their Chebyshev radius around the target (a lower bound on their
#   sweep count, see below) and relaxed in sub-blocks of ``SUB_BLOCK`` grids, so a
#   sub-block stops with its own slowest grid, not the batch's;
# * a sub-block is laid out [H, W, b] (batch minor: shifts along H and W are plain
#   offsets and the arithmetic vectorises over b) and small enough to stay in cache;
# * two phases. Testing convergence costs about as much as a sweep on this backend, so
#   the first ``n0 = min(radius) - 1`` sweeps of a sub-block run unchecked: with every cost
#   finite, a grid of radius r has cells that are still ``inf`` until sweep r, so it
#   cannot have converged before sweep r + 1. After that every sweep is checked per
#   grid, and a grid's count is the first sweep that changed nothing, exactly as in the
#   single-grid loop. Extra sweeps after convergence change nothing (a Jacobi sweep's
#   fixed point is its fixed point), so a sub-block may run on for its slowest grid;
# * the radius bound fails only where impassable cells wall off the far cells. A grid
#   whose first checked sweep already changed nothing may have converged inside the
#   unchecked phase; such grids (if any) are recounted from the start with every sweep
#   checked, so their counts stay exact too.

SUB_BLOCK = 128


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


def _relax_block(cost, target_ij, cell: float):
    """Relax b grids together. cost [H, W, b], target_ij [b, 2] -> (dist [H, W, b], it [b])."""
    h, w, b = cost.shape
    lengths = step_lengths(cell)
    straight = float(lengths[1])  # (-1, 0)
    diag = float(lengths[0])  # (-1, -1)
    assert all(float(lengths[d]) == (diag if (di != 0 and dj != 0) else straight)
               for d, (di, dj) in enumerate(OFFSETS))
    # The same products as neighbour_step_values (lengths[d] * c_b, rounded on their own).
    # The barrier keeps XLA from fusing them into the adds of a sweep, where LLVM would
    # contract multiply + add into one FMA and round differently from the plain loop.
    step_s, step_d = lax.optimization_barrier((lengths[1] * cost, lengths[0] * cost))
    i = jnp.arange(h)[:, None, None]
    j = jnp.arange(w)[None, :, None]
    is_t = (i == target_ij[:, 0][None, None]) & (j == target_ij[:, 1][None, None])
    dist0 = jnp.where(is_t, 0.0, jnp.inf).astype(cost.dtype)

    def sweep(x):
        return _sweep_batched(x, step_s, step_d)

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


def _distance_batched(cost, target_ij, cell: float, sub_block: int = SUB_BLOCK):
    """Batched ``distance_one``. cost [B, H, W], target_ij [B, 2] -> ([B, H, W], [B]).

    Costs that are all >= 0 (every map ``cell_cost`` makes) take the fast sub-block path;
    anything else (NaN, negative costs, which may not converge within the H*W cap) takes
    the plain vmapped loop, so results stay identical to it for every input.
    """
    plain = jax.vmap(lambda c, t: distance_one(c, t, cell))
    return lax.cond(jnp.all(cost >= 0), lambda c, t: _distance_fast(c, t, cell, sub_block), plain, cost, target_ij)


def _distance_fast(cost, target_ij, cell: float, sub_block: int = SUB_BLOCK):
    """``_distance_batched`` for non-negative costs (see the comment above ``SUB_BLOCK``)."""
    B, h, w = cost.shape
    sb = min(sub_block, B)
    n = -(-B // sb)
    order = jnp.argsort(_chebyshev_radius(target_ij, h, w))  # similar sweep counts share a sub-block
    pad = n * sb - B
    order = jnp.concatenate([order, jnp.broadcast_to(order[-1:], (pad,))]) if pad else order
    c = cost[order].reshape(n, sb, h, w)
    t = target_ij[order].reshape(n, sb, 2)

    def block(a):
        # [sb, H, W] <-> [H, W, sb] inside the block: a cache-sized transpose is ~4x
        # cheaper here than one strided transpose of the whole batch
        d, it = _relax_block(a[0].transpose(1, 2, 0), a[1], cell)
        return d.transpose(2, 0, 1), it

    d, it = lax.map(block, (c, t))
    d = d.reshape(n * sb, h, w)[:B]
    it = it.reshape(n * sb)[:B]
    inv = jnp.zeros(B, order.dtype).at[order[:B]].set(jnp.arange(B, dtype=order.dtype))
    return d[inv], it[inv]


def with_batch_rule(one, batched):
    """``one(cost, target_ij)`` for one grid, with ``batched(cost [B, H, W], target_ij [B, 2])``
    used in its place under ``jax.vmap`` (unbatched arguments are broadcast first)."""

    @jax.custom_batching.custom_vmap
    def fn(cost, target_ij):
        return one(cost, target_ij)

    @fn.def_vmap
    def _rule(axis_size, in_batched, cost, target_ij):
        cost_b, target_b = in_batched
        if not cost_b:
            cost = jnp.broadcast_to(cost, (axis_size,) + cost.shape)
        if not target_b:
            target_ij = jnp.broadcast_to(target_ij, (axis_size,) + target_ij.shape)
        return batched(cost, jnp.asarray(target_ij, jnp.int32)), (True, True)

    return fn


@functools.lru_cache(maxsize=None)
def _relaxer(cell: float, sub_block: int):
    """``distance_one`` for one cell size, with the fast batch rule attached."""
    return with_batch_rule(lambda c, t: distance_one(c, t, cell),
                           lambda c, t: _distance_batched(c, t, cell, sub_block))


@functools.partial(jax.jit, static_argnames=("cell", "sub_block"))
def distance_to_target(cost, target_ij, *, cell: float = 0.2, sub_block: int = SUB_BLOCK):
    """Cost-to-go to ``target_ij`` from every cell, by value iteration until convergence.

    cost [H, W] entering cost per metre (``+inf`` impassable), target_ij [2] int.
    Returns (dist [H, W], iterations [] int32): ``dist = +inf`` where the target cannot be
    reached; ``dist[target] = 0``. ``iterations`` counts sweeps including the final one that
    changed nothing (at most ``H*W``). Under ``jax.vmap`` a batch rule computes the same
    distances and counts faster (see the comment above ``SUB_BLOCK``), in sub-blocks of
    ``sub_block`` grids (a tuning knob only: every value gives the same bits).
    """
    return _relaxer(float(cell), int(sub_block))(cost, jnp.asarray(target_ij, jnp.int32))
