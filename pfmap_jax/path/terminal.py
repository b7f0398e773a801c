"""Cost-to-go from a terminal cost, and the descent that stops where moving no longer pays.

``pfmap_plus`` makes the destination a term of the map (``motion.goal``): instead of 0 at
one target cell and +inf elsewhere, the relaxation starts from a terminal cost ``T`` on
every cell and converges to::

    V(a) = min( T(a), min_d |d| cost[a+d] + V(a+d) )  =  min_e [ path cost(a -> e) + T(e) ]

(``relax_from``: Bellman-Ford sweeps, ``relax.relax_once``, until nothing changes; at most
``H*W`` sweeps, the count returned as in ``relax.distance_one``). With ``T`` = 0 at a target
and +inf elsewhere it is ``distance_to_target`` (tested). ``descend`` walks greedily from
the start while the best neighbour's ``|d| cost + V`` is below the current cell's terminal
cost (ties stop), so the path ends at the cell that minimises path cost plus terminal cost.
Because every step costs > 0, V strictly falls along the descent: no cycles.

Under ``jax.vmap`` a batch rule computes the same values and sweep counts, bit for bit, in
the [H, W, b] sub-block layout of ``relax._relax_block``. Its unchecked first phase does
not apply here: its bound (a grid of Chebyshev radius r still has +inf cells until sweep r)
needs every cell but the target to start at +inf, and with a terminal cost every passable
cell starts finite, so a grid may converge after its first sweep. Every sweep is checked
instead; sub-blocks are ordered by the Chebyshev radius around the terminal minimum (a
heuristic for similar sweep counts, not a bound), so a sub-block stops with its own slowest
grid. Written for ONE grid; vmap for a batch.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.path.cost import OFFSETS, step_lengths
from pfmap_jax.path.relax import SUB_BLOCK, _checked_sweeps, _chebyshev_radius, _sweep_batched, relax_once


class _Carry(NamedTuple):
    value: jax.Array  # [H, W]
    changed: jax.Array  # [] bool
    it: jax.Array  # [] int32


def relax_from_one(cost, init, cell: float):
    """The definition (single grid): cost [H, W] per metre (+inf impassable), init [H, W]
    terminal cost -> (V [H, W], sweeps [] int32, counting the last one that changed nothing)."""
    h, w = cost.shape

    def body(c: _Carry):
        new = relax_once(c.value, cost, cell)
        return _Carry(new, jnp.any(new != c.value), c.it + 1)

    out = lax.while_loop(lambda c: c.changed & (c.it < h * w), body,
                         _Carry(init.astype(cost.dtype), jnp.array(True), jnp.array(0, jnp.int32)))
    return out.value, out.it


def _relax_from_block(cost, init, cell: float):
    """b grids together: cost, init [H, W, b] -> (V [H, W, b], sweeps [b]); every sweep checked."""
    h, w, b = cost.shape
    lengths = step_lengths(cell)
    assert all(float(lengths[d]) == float(lengths[0] if (di != 0 and dj != 0) else lengths[1])
               for d, (di, dj) in enumerate(OFFSETS))
    # the same products as neighbour_step_values, kept out of the sweep's adds (no FMA)
    step_s, step_d = lax.optimization_barrier((lengths[1] * cost, lengths[0] * cost))
    cap = h * w
    value, active, count, _ = _checked_sweeps(lambda x: _sweep_batched(x, step_s, step_d), init.astype(cost.dtype),
                                              jnp.ones(b, bool), jnp.zeros(b, jnp.int32), jnp.array(0, jnp.int32), cap)
    return value, jnp.where(active, cap, jnp.minimum(count, cap)).astype(jnp.int32)


def _relax_from_fast(cost, init, cell: float, sub_block: int):
    B, h, w = cost.shape
    sb = min(sub_block, B)
    n = -(-B // sb)
    flat = jnp.argmin(jnp.where(jnp.isnan(init), jnp.inf, init).reshape(B, -1), axis=1)
    centre = jnp.stack([flat // w, flat % w], axis=1).astype(jnp.int32)
    order = jnp.argsort(_chebyshev_radius(centre, h, w))
    pad = n * sb - B
    order = jnp.concatenate([order, jnp.broadcast_to(order[-1:], (pad,))]) if pad else order
    c = cost[order].reshape(n, sb, h, w)
    t = init[order].reshape(n, sb, h, w)

    def block(a):
        v, it = _relax_from_block(a[0].transpose(1, 2, 0), a[1].transpose(1, 2, 0), cell)
        return v.transpose(2, 0, 1), it

    v, it = lax.map(block, (c, t))
    v = v.reshape(n * sb, h, w)[:B]
    it = it.reshape(n * sb)[:B]
    inv = jnp.zeros(B, order.dtype).at[order[:B]].set(jnp.arange(B, dtype=order.dtype))
    return v[inv], it[inv]


def _relax_from_batched(cost, init, cell: float, sub_block: int = SUB_BLOCK):
    """Batched ``relax_from_one``: cost, init [B, H, W] -> ([B, H, W], [B]). Non-negative costs
    and NaN-free terminal costs take the sub-block path; anything else the plain vmapped loop
    (the fast sweep's min differs from ``jnp.minimum`` only for NaN)."""
    plain = jax.vmap(lambda c, t: relax_from_one(c, t, cell))
    ok = jnp.all(cost >= 0) & ~jnp.any(jnp.isnan(init))
    return lax.cond(ok, lambda c, t: _relax_from_fast(c, t, cell, sub_block), plain, cost, init)


@functools.lru_cache(maxsize=None)
def _relaxer(cell: float, sub_block: int):
    @jax.custom_batching.custom_vmap
    def fn(cost, init):
        return relax_from_one(cost, init, cell)

    @fn.def_vmap
    def _rule(axis_size, in_batched, cost, init):
        if not in_batched[0]:
            cost = jnp.broadcast_to(cost, (axis_size,) + cost.shape)
        if not in_batched[1]:
            init = jnp.broadcast_to(init, (axis_size,) + init.shape)
        return _relax_from_batched(cost, init, cell, sub_block), (True, True)

    return fn


def relax_from(cost, init, *, cell: float = 0.2, sub_block: int = SUB_BLOCK):
    """Cost-to-go with terminal cost ``init`` [H, W] (module docstring). cost [H, W] per metre.
    Returns (V [H, W], sweeps [] int32). Under ``jax.vmap`` the batch rule gives the same bits."""
    return _relaxer(float(cell), int(sub_block))(cost, init)


TIE_RTOL = 1e-4  # relative gap under which two moves of the descent count as tied


class _DescentCarry(NamedTuple):
    buf: jax.Array  # [n_max, 2] int32 cells so far
    k: jax.Array  # [] int32 cells written
    nxt: jax.Array  # [2] int32 the best neighbour of the last cell
    go: jax.Array  # [] bool moving there beats stopping


class Descent(NamedTuple):
    """Output of ``descend`` (leading [B] when batched)."""

    cells: jax.Array  # [n_max, 2] int32, padded with the last cell
    length: jax.Array  # [] int32 cells of the path (start included)
    truncated: jax.Array  # [] bool: still descending after n_max cells


def descend(value, cost, init, start_ij, *, cell: float = 0.2, n_max: int = 64) -> Descent:
    """Greedy descent on V [H, W] from start_ij [2] while moving beats stopping: the best
    neighbour's ``|d| cost + V`` is below the terminal cost ``init`` of the current cell (ties
    stop). cost [H, W] per metre. A start with V = +inf does not move. With a pinned ``init``
    (0 at the target, +inf elsewhere) it is ``walk.extract_path`` (tested)."""
    h, w = value.shape
    offsets = jnp.asarray(OFFSETS)
    lengths = jnp.asarray(step_lengths(cell))

    def moves(cur):
        nbr = cur + offsets
        inside = (nbr[:, 0] >= 0) & (nbr[:, 0] < h) & (nbr[:, 1] >= 0) & (nbr[:, 1] < w)
        ni, nj = jnp.clip(nbr[:, 0], 0, h - 1), jnp.clip(nbr[:, 1], 0, w - 1)
        vals = jnp.where(inside, lengths * cost[ni, nj] + value[ni, nj], jnp.inf)  # [8]
        best = jnp.min(vals)
        # moves within TIE_RTOL of the best are tied (equal-cost staircases differ only by
        # float rounding); the first tied move in OFFSETS order is taken
        b = jnp.argmax(vals <= best + TIE_RTOL * jnp.abs(jnp.where(jnp.isfinite(best), best, 0.0)))
        stop = init[cur[0], cur[1]]
        # moving must beat stopping by more than the tie gap (an infinite terminal cost: any
        # finite move beats it)
        stop = stop - TIE_RTOL * jnp.abs(jnp.where(jnp.isfinite(stop), stop, 0.0))
        return nbr[b], vals[b] < stop

    def body(c: _DescentCarry):
        nxt, go = moves(c.nxt)
        return _DescentCarry(c.buf.at[c.k].set(c.nxt), c.k + 1, nxt, go)

    start_ij = jnp.asarray(start_ij, jnp.int32)
    nxt0, go0 = moves(start_ij)
    c0 = _DescentCarry(jnp.broadcast_to(start_ij, (n_max, 2)).astype(jnp.int32), jnp.array(1, jnp.int32), nxt0,
                       go0 & jnp.isfinite(value[start_ij[0], start_ij[1]]))
    out = lax.while_loop(lambda c: c.go & (c.k < n_max), body, c0)
    buf, k, go = out.buf, out.k, out.go
    last = buf[k - 1]
    return Descent(jnp.where((jnp.arange(n_max) < k)[:, None], buf, last), k, go)
