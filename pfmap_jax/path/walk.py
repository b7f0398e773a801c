"""From converged distances to a trajectory, for a batch: greedy descent and the arc-length walk.

``greedy_descent`` follows the cheapest neighbour from each start cell down to its target
(the first minimum of ``|d| cost[b] + dist[b]`` over the 8-neighbours b, in ``OFFSETS``
order); ``walk_cells`` turns each cell path into ``p`` points at uniform arc length (the
exact start and destination points at the ends, cell centres between); ``batch_paths`` is
the two together, the predictor's path stage. One query is a batch of one.

Layout:

* ``successors``: the greedy step of every cell at once (8 shifted slices of the grids
  padded with ``inf``, first minimum). Following it from the start cell is one gather per
  step for the whole batch, a fixed-length scan into ``[B, T]`` (``T_CELLS`` = 64 cells).
* ``walk_cells``: the polyline of those T cells resampled. XLA:CPU's cumulative sum is
  blocked with the block of a prefix fixed by its index, and the polyline is constant past
  its end, so the prefixes and the total over T segments equal those over any longer
  buffer of the same path; ``lower_bound`` is ``searchsorted(s, t, side="left")`` as a
  branchless binary search.
* A path longer than T cells (or a non-finite start or end) anywhere in the batch runs the
  same descent and walk at full length (``T = H*W``, the longest path a grid holds) for the
  whole batch (``lax.cond``), so every output is that of the full-length descent.

Fallback: when the target is unreachable or the start cell is impassable the path is the
start cell alone (``length = 1``, ``reached = False``), walked as the straight line from
the start point to the end point in ``p`` steps.

Shapes: dist, cost [B, H, W] float32; start_xy, target_xy [B, 2] agent frame; cells
[B, T] int32 positions on the grid padded by one ring and flattened (``(H + 2) * (W + 2)``
of them, see ``successors``); length [B] int32; reached [B] bool; trajectories [B, p, 2].
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import OFFSETS, step_lengths

T_CELLS = 64  # cells kept per path by the short layout (a longer path runs the full length)


# ----------------------------------------------------------------------------- descent


def successors(dist, cost, cell: float):
    """Greedy next cell of every cell, in padded flat coordinates.

    dist, cost [B, H, W] -> succ [B, n] int32 with n = (H-1)(W+2) + W: entry m is padded
    position ``P0 + m`` (``P0 = W + 3``, cell (0, 0); position ``(i+1)(W+2) + j+1`` is cell
    (i, j)) and holds the padded position of its next cell; the entries that fall on the
    two padding columns between rows are meaningless and never read.

    Among the in-grid 8-neighbours b of a, the first (in ``OFFSETS`` order) minimum of
    ``len_d * cost[b] + dist[b]``. On the grids padded with one ring of ``inf`` and
    flattened, every neighbour is a constant offset, so each direction is a contiguous
    slice and the loop vectorises with no per-element index arithmetic (outside cells give
    ``len * inf + inf = inf``, never a minimum).
    """
    B, h, w = dist.shape
    wp = w + 2
    lengths = step_lengths(cell)
    pc = jnp.pad(cost, ((0, 0), (1, 1), (1, 1)), constant_values=jnp.inf).reshape(B, -1)
    pd = jnp.pad(dist, ((0, 0), (1, 1), (1, 1)), constant_values=jnp.inf).reshape(B, -1)
    lo, n = wp + 1, (h - 1) * wp + w
    best = best_off = None
    for d, (di, dj) in enumerate(OFFSETS):
        o = int(di) * wp + int(dj)
        c_b = lax.slice_in_dim(pc, lo + o, lo + o + n, axis=1)  # [B, n]
        v_b = lax.slice_in_dim(pd, lo + o, lo + o + n, axis=1)
        val = lengths[d] * c_b + v_b
        if best is None:
            best, best_off = val, jnp.full(val.shape, o, jnp.int32)
        else:
            better = val < best  # strict: the first minimum wins, as argmin
            best = jnp.where(better, val, best)
            best_off = jnp.where(better, o, best_off)
    return jnp.arange(lo, lo + n, dtype=jnp.int32)[None] + best_off


def padded_index(i, j, w: int):
    """Padded flat position of cell (i, j) (see ``successors``)."""
    return (i + 1) * (w + 2) + (j + 1)


def follow(succ, start, target, ok, n_max: int, lo: int, t_cells: int = T_CELLS):
    """Follow ``succ`` (``successors``) from ``start`` [B] to ``target`` [B] (padded positions)
    where ``ok``; ``lo`` is the padded position of ``succ``'s entry 0.

    Returns (cells [B, t_cells] padded positions, the path then its last cell repeated; length [B];
    reached [B]; overflow [] bool: some row did not end within t_cells cells). At most
    ``n_max`` cells; a row that is not ``ok`` is its start cell alone, not reached. A
    fixed-length scan (one gather per step for the batch): no loop-carried buffer to copy,
    and no per-step convergence test.
    """
    steps = min(t_cells, n_max) - 1

    def step(c, _):
        cur, done = c
        nxt = jnp.take_along_axis(succ, cur[:, None] - lo, axis=1)[:, 0]
        cur = jnp.where(done, cur, nxt)
        return (cur, done | (cur == target)), cur

    done0 = (~ok) | (start == target)
    (cur, done), path = lax.scan(step, (start, done0), None, length=steps)  # path [steps, B]
    cells = jnp.concatenate([start[None], path], axis=0).T  # [B, steps + 1]
    # length: 1 + the steps taken before reaching the target (or the cap)
    at_t = jnp.concatenate([done0[None], path == target[None]], axis=0)  # [steps + 1, B]
    first = jnp.argmax(at_t, axis=0).astype(jnp.int32)
    length = jnp.where(jnp.any(at_t, axis=0), first + 1, steps + 1)
    length = jnp.where(ok, length, 1)
    overflow = jnp.any(~done) & (steps + 1 < n_max)
    reached = ok & (cur == target)
    if steps + 1 < t_cells:
        cells = jnp.pad(cells, ((0, 0), (0, t_cells - steps - 1)), mode="edge")
    # past its end a row repeats its last cell
    last = jnp.take_along_axis(cells, (length - 1)[:, None], axis=1)
    cells = jnp.where(jnp.arange(t_cells)[None, :] < length[:, None], cells, last)
    return cells, length, reached, overflow


def greedy_descent(dist, cost, start_ij, target_ij, *, cell: float, t_cells: int = T_CELLS):
    """Greedy descent on converged distances: dist, cost [B, H, W], start_ij, target_ij [B, 2] int.

    Returns (cells [B, t_cells] padded positions, length [B], reached [B], overflow []: some
    path is longer than ``t_cells`` cells). ``t_cells = H*W`` holds every path. A start that
    is impassable or has ``dist = inf`` is its cell alone, not reached.
    """
    B, h, w = dist.shape
    si, sj = start_ij[:, 0], start_ij[:, 1]
    df, cf = dist.reshape(B, h * w), cost.reshape(B, h * w)
    s_d = jnp.take_along_axis(df, (si * w + sj)[:, None], axis=1)[:, 0]
    s_c = jnp.take_along_axis(cf, (si * w + sj)[:, None], axis=1)[:, 0]
    ok = jnp.isfinite(s_d) & jnp.isfinite(s_c)
    succ = successors(dist, cost, cell)
    start, target = padded_index(si, sj, w), padded_index(target_ij[:, 0], target_ij[:, 1], w)
    return follow(succ, start, target, ok, h * w, w + 3, t_cells)


def cell_path(dist, cost, start_ij, target_ij, *, cell: float = 0.2):
    """``greedy_descent`` at full length with (i, j) cells: -> (cells [B, H*W, 2] int32, length [B],
    reached [B]); ``cells[b, :length[b]]`` runs from the start to the target inclusive, later
    entries repeat the last cell."""
    h, w = dist.shape[1:]
    cells, length, reached, _ = greedy_descent(dist, cost, jnp.asarray(start_ij, jnp.int32),
                                               jnp.asarray(target_ij, jnp.int32), cell=cell, t_cells=h * w)
    return jnp.stack([cells // (w + 2) - 1, cells % (w + 2) - 1], axis=-1), length, reached


# ----------------------------------------------------------------------------- walk


def _rounded_norm(v):
    """``grid.safe_norm`` over a last axis of 2 with each square rounded alone and materialised
    (a product reduction over ``(x * x, 1)``), so that XLA cannot contract a square into the
    sum: the resampled points then do not depend on how many padding rows follow a path."""
    sq2 = jnp.prod(jnp.stack([v * v, jnp.ones_like(v)], axis=-1), axis=-1)
    sq = sq2[..., 0] + sq2[..., 1]
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _before(a, b):
    """``a < b`` in the order of ``jnp.searchsorted``: NaN after every number."""
    return (a < b) | (jnp.isnan(b) & ~jnp.isnan(a))


def lower_bound(s, t):
    """First index with ``s[idx] >= t`` for a non-decreasing s [M] and queries t [p] -> [p].

    ``searchsorted(s, t, side="left")`` (NaN sorting last) as a branchless binary search of
    ceil(log2 M) + 1 static steps (a gather each, vectorised over t).
    """
    base = jnp.zeros(t.shape, jnp.int32)
    n = s.shape[0]
    while n > 1:
        half = n // 2
        base = jnp.where(_before(s[base + half], t), base + half, base)
        n -= half
    return base + _before(s[base], t).astype(jnp.int32)


def resample_at(verts, frac):
    """Points at arc-length fractions ``frac`` [p] (in [0, 1], ascending) along a polyline
    verts [M, 2] -> [p, 2].

    Zero-length segments are allowed (padding): rows that only repeat the last vertex do not
    change the result. A fraction of 1 gives ``verts[-1]`` exactly; a zero-length polyline
    gives ``verts[0]`` everywhere. Differentiable in ``verts`` almost everywhere.
    """
    seg = _rounded_norm(verts[1:] - verts[:-1])  # [M-1]
    s = jnp.concatenate([jnp.zeros((1,), verts.dtype), jnp.cumsum(seg)])  # [M]
    t = s[-1] * frac  # [p]
    # First vertex with s >= t: then s[idx-1] < t <= s[idx], a segment of positive length.
    idx = jnp.clip(lower_bound(s, t), 1, verts.shape[0] - 1)
    s0, s1 = s[idx - 1], s[idx]
    span = s1 - s0
    w = jnp.where(span > 0, (t - s0) / jnp.where(span > 0, span, 1.0), 1.0)[:, None]
    pts = (1.0 - w) * verts[idx - 1] + w * verts[idx]
    return jnp.where((frac >= 1.0)[:, None], verts[-1], pts)


def resample_polyline(verts, p: int):
    """``resample_at`` the fractions 1/p .. p/p: verts [M, 2] -> [p, 2], the last point ``verts[-1]``."""
    return resample_at(verts, jnp.arange(1, p + 1, dtype=verts.dtype) / p)


def resample(verts, p: int):
    """``resample_polyline`` over a batch: verts [B, M, 2] -> [B, p, 2]."""
    return jax.vmap(lambda v: resample_polyline(v, p))(verts)


def cell_vertices(cells, length, start_xy, end_xy, grid: GridConfig, n_vert: int):
    """The polyline of a cell path: exact start, inner cell centres, exact end, padded with
    the end. cells [B, T] padded positions, length [B] -> verts [B, n_vert, 2] (n_vert <= T + 1)."""
    B, t_cells = cells.shape
    wp = grid.cols + 2
    k = jnp.arange(n_vert)
    c = cells[:, jnp.minimum(k, t_cells - 1)]
    centres = grid.centre_of(c // wp - 1, c % wp - 1).astype(jnp.float32)  # [B, n_vert, 2]
    nv = jnp.maximum(length, 2)[:, None, None]
    verts = jnp.where((k == 0)[None, :, None], start_xy[:, None, :], centres)
    return jnp.where(k[None, :, None] >= nv - 1, end_xy[:, None, :], verts)


def walk_cells(cells, length, start_xy, end_xy, grid: GridConfig, p: int):
    """The cell paths walked in ``p`` steps at uniform arc length: [B, p, 2] (the last point
    ``end_xy``; all ``start_xy`` for a zero-length polyline)."""
    t_cells = cells.shape[1]
    verts = cell_vertices(cells, length, start_xy, end_xy, grid, t_cells + 1)
    return resample(verts, p)


# ----------------------------------------------------------------------------- descent that stops


TIE_RTOL = 1e-4  # relative gap under which two moves of the descent count as tied


def _tie_gap(x):
    """The tie gap at a value x [...]: TIE_RTOL * |x|, 0 where x is infinite (so an infinite
    value keeps its own meaning and no inf - inf arises)."""
    return TIE_RTOL * jnp.abs(jnp.where(jnp.isfinite(x), x, 0.0))


class _DescentCarry(NamedTuple):
    buf: jax.Array  # [n_max, 2] int32 cells so far
    k: jax.Array  # [] int32 cells written
    nxt: jax.Array  # [2] int32 the best neighbour of the last cell
    go: jax.Array  # [] bool moving there beats stopping


class Descent(NamedTuple):
    """Output of ``stopping_descent`` (leading [B] when batched)."""

    cells: jax.Array  # [n_max, 2] int32, padded with the last cell
    length: jax.Array  # [] int32 cells of the path (start included)
    truncated: jax.Array  # [] bool: still descending after n_max cells


def stopping_descent(value, cost, init, start_ij, *, cell: float = 0.2, n_max: int = 64) -> Descent:
    """Greedy descent on V [H, W] from start_ij [2] while moving beats stopping: the best
    neighbour's ``|d| cost + V`` is below the terminal cost ``init`` of the current cell by
    more than the tie gap (``_tie_gap``; ties stop), and moves within that gap of the best are
    taken in OFFSETS order. cost [H, W] per metre. A start with V = +inf does not move. With a pinned ``init``
    (0 at the target, +inf elsewhere) it is ``greedy_descent`` (tested). Written for one grid;
    vmapped by the caller. Returns ``Descent(cells [n_max, 2], length [], truncated [])``."""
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
        b = jnp.argmax(vals <= best + _tie_gap(best))
        stop = init[cur[0], cur[1]]
        # moving must beat stopping by more than the tie gap (an infinite terminal cost: any
        # finite move beats it)
        stop = stop - _tie_gap(stop)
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


# ----------------------------------------------------------------------------- the stage


def descend_points(dist, cost, start_xy, target_xy, grid: GridConfig, t_cells: int = T_CELLS):
    """``greedy_descent`` from the cells of points: start_xy, target_xy [B, 2] (``grid.cell_of``,
    clipped into the grid). Returns (cells [B, t_cells], length [B], reached [B], long []:
    the batch needs the full length, a path over ``t_cells`` cells or a non-finite point)."""
    si, sj, _ = grid.cell_of(start_xy)
    ti, tj, _ = grid.cell_of(target_xy)
    cells, length, reached, overflow = greedy_descent(dist, cost, jnp.stack([si, sj], -1), jnp.stack([ti, tj], -1),
                                                      cell=grid.cell, t_cells=t_cells)
    finite = jnp.all(jnp.isfinite(start_xy)) & jnp.all(jnp.isfinite(target_xy))
    return cells, length, reached, overflow | ~finite


def batch_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Greedy descent + walk for a batch: dist, cost [B, H, W], start_xy, target_xy [B, 2]
    -> (traj [B, p, 2], reached [B]). A batch with a path over ``t_cells`` cells runs at full length."""
    cells, length, reached, long = descend_points(dist, cost, start_xy, target_xy, grid, t_cells)

    def full():
        c, n, r, _ = descend_points(dist, cost, start_xy, target_xy, grid, grid.rows * grid.cols)
        return walk_cells(c, n, start_xy, target_xy, grid, p), r

    return lax.cond(long, full, lambda: (walk_cells(cells, length, start_xy, target_xy, grid, p), reached))
