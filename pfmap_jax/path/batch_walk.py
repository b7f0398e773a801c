"""The path stage for a batch: greedy descent and arc-length walk (``path.walk``'s
``extract_path`` + ``walk_path``), the same bits as those vmapped, several times faster.

``extract_path`` and ``walk_path`` (one agent) stay the definition; they also run here,
vmapped, for a batch the fast layout cannot hold (``batch_paths``), and the tests compare
the two (``tests/test_batch_path.py``). Under ``jax.vmap`` on XLA:CPU the old kernels paid:

* ``extract_path``: a ``while_loop`` over the path, each step gathering 8 neighbours per
  query and writing the next cell into an ``[H*W, 2]`` buffer by a batched scatter; then
  ``walk_path`` turned all ``H*W + 1`` buffer rows into vertices, their ``H*W`` segment
  lengths, a cumulative sum and a ``searchsorted``: ~630 rows of work for paths of ~13 cells.

Here:

* ``successors``: the greedy step of every cell at once (8 shifted slices of the grids
  padded with ``inf``, first minimum): dense and vectorised. Following it from the start
  cell is one gather per step for the whole batch, a fixed-length scan into ``[B, T]``
  (``T_CELLS`` = 64).
* ``walk_cells``: the same polyline and resampling on those T cells. Bit for bit: XLA:CPU's
  cumulative sum is blocked with the block of a prefix fixed by its index, and the polyline
  is constant past its end, so the prefixes and the total over T segments equal those over
  H*W; ``searchsorted(s, t)`` on a non-decreasing ``s`` is a binary search (``lower_bound``).
* A path longer than T cells (or a non-finite start or end) anywhere in the batch sends the
  whole batch through the old kernels (``lax.cond``), so every output stays exact.

Dtypes: float32 distances, costs and points (those of the relaxation); int32 padded flat
cell positions (``(H + 2) * (W + 2)`` of them) and lengths; bool masks.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import OFFSETS, step_lengths
from pfmap_jax.path.walk import extract_path, walk_path

T_CELLS = 64  # cells kept per path by the fast descent (longer paths take the old kernels)


# ----------------------------------------------------------------------------- descent


def successors(dist, cost, cell: float):
    """Greedy next cell of every cell, in padded flat coordinates.

    dist, cost [B, H, W] -> succ [B, n] int32 with n = (H-1)(W+2) + W: entry m is padded
    position ``P0 + m`` (``P0 = W + 3``, cell (0, 0); position ``(i+1)(W+2) + j+1`` is cell
    (i, j)) and holds the padded position of its next cell; the entries that fall on the
    two padding columns between rows are meaningless and never read.

    The step of ``extract_path``: among the in-grid 8-neighbours b of a, the first (in
    ``OFFSETS`` order) minimum of ``len_d * cost[b] + dist[b]``. On the grids padded with one
    ring of ``inf`` and flattened, every neighbour is a constant offset, so each direction
    is a contiguous slice and the loop vectorises with no per-element index arithmetic
    (outside cells give ``len * inf + inf = inf``, the value ``extract_path`` gives them).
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
    reached [B]; overflow [] bool: some row did not end within t_cells cells). The rules
    of ``extract_path``: at most ``n_max`` cells; a row that is not ``ok`` is its start
    cell alone, not reached. A fixed-length scan (one gather per step for the batch): no
    loop-carried buffer to copy, and no per-step convergence test.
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
    # past its end a row repeats its last cell, as extract_path pads its buffer
    last = jnp.take_along_axis(cells, (length - 1)[:, None], axis=1)
    cells = jnp.where(jnp.arange(t_cells)[None, :] < length[:, None], cells, last)
    return cells, length, reached, overflow


# ----------------------------------------------------------------------------- walk


def _squares(x):
    """``x * x`` rounded alone and materialised (see ``maps.batch_terms._squares``): a product
    reduction over ``(x * x, 1)``, cheaper here than the old YNN sum over a trailing 2."""
    return jnp.prod(jnp.stack([x * x, jnp.ones_like(x)], axis=-1), axis=-1)


def _safe_norm(v):
    """``shortest_path._safe_norm`` (sum of two separately rounded squares, then sqrt)."""
    sq2 = _squares(v)
    sq = sq2[..., 0] + sq2[..., 1]
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def lower_bound(s, t):
    """First index with ``s[idx] >= t`` for a non-decreasing s [M] and queries t [p] -> [p].

    ``searchsorted(s, t, side="left")`` as a branchless binary search of ceil(log2 M) + 1
    static steps (a gather each, vectorised over t).
    """
    base = jnp.zeros(t.shape, jnp.int32)
    n = s.shape[0]
    while n > 1:
        half = n // 2
        base = jnp.where(s[base + half] < t, base + half, base)
        n -= half
    return base + (s[base] < t).astype(jnp.int32)


def resample_row(verts, p: int):
    """``shortest_path.resample_polyline`` without ``searchsorted``: verts [M, 2] -> [p, 2].

    The same bits as the old function on any M' >= M rows that only repeat the last vertex
    (see the module docstring). Written per row and vmapped, like the old one, so that
    XLA fuses (and contracts) the interpolation the same way.
    """
    seg = _safe_norm(verts[1:] - verts[:-1])  # [M-1]
    s = jnp.concatenate([jnp.zeros((1,), verts.dtype), jnp.cumsum(seg)])  # [M]
    total = s[-1]
    t = total * (jnp.arange(1, p + 1, dtype=verts.dtype) / p)  # [p]
    idx = jnp.clip(lower_bound(s, t), 1, verts.shape[0] - 1)
    s0, s1 = s[idx - 1], s[idx]
    span = s1 - s0
    frac = jnp.where(span > 0, (t - s0) / jnp.where(span > 0, span, 1.0), 1.0)[:, None]
    pts = (1.0 - frac) * verts[idx - 1] + frac * verts[idx]
    return pts.at[-1].set(verts[-1])


def resample(verts, p: int):
    """``resample_row`` over a batch: verts [B, M, 2] -> [B, p, 2]."""
    return jax.vmap(lambda v: resample_row(v, p))(verts)


def cell_vertices(cells, length, start_xy, end_xy, grid: GridConfig, n_vert: int):
    """The polyline of ``walk_path``: exact start, inner cell centres, exact end, padded with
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
    """``walk_path`` for a batch of paths of at most T cells: [B, p, 2], the same bits."""
    t_cells = cells.shape[1]
    verts = cell_vertices(cells, length, start_xy, end_xy, grid, t_cells + 1)
    return resample(verts, p)


# ----------------------------------------------------------------------------- the stage


def per_agent_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int):
    def one(d, c, s_xy, t_xy):
        si, sj, _ = grid.cell_of(s_xy)
        ti, tj, _ = grid.cell_of(t_xy)
        cells, length, reached = extract_path(d, c, jnp.stack([si, sj]), jnp.stack([ti, tj]), cell=grid.cell)
        return walk_path(cells, length, s_xy, t_xy, grid, p), reached

    return jax.vmap(one)(dist, cost, start_xy, target_xy)


def descend(dist, cost, start_xy, target_xy, grid: GridConfig, t_cells: int = T_CELLS):
    """Fast ``extract_path`` for a batch. Returns (cells [B, t_cells] padded positions, length [B],
    reached [B], fallback []: the batch must take the old kernels)."""
    B, h, w = dist.shape
    si, sj, _ = grid.cell_of(start_xy)
    ti, tj, _ = grid.cell_of(target_xy)
    df, cf = dist.reshape(B, h * w), cost.reshape(B, h * w)
    s_d = jnp.take_along_axis(df, (si * w + sj)[:, None], axis=1)[:, 0]
    s_c = jnp.take_along_axis(cf, (si * w + sj)[:, None], axis=1)[:, 0]
    ok = jnp.isfinite(s_d) & jnp.isfinite(s_c)
    succ = successors(dist, cost, grid.cell)
    start, target = padded_index(si, sj, w), padded_index(ti, tj, w)
    cells, length, reached, overflow = follow(succ, start, target, ok, h * w, w + 3, t_cells)
    finite = jnp.all(jnp.isfinite(start_xy)) & jnp.all(jnp.isfinite(target_xy))
    return cells, length, reached, overflow | ~finite


def batch_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Greedy descent + walk for a batch: dist, cost [B, H, W], start_xy, target_xy [B, 2]
    -> (traj [B, p, 2], reached [B]), the same bits as ``per_agent_paths``."""
    cells, length, reached, fallback = descend(dist, cost, start_xy, target_xy, grid, t_cells)
    return lax.cond(
        fallback,
        lambda: per_agent_paths(dist, cost, start_xy, target_xy, grid, p),
        lambda: (walk_cells(cells, length, start_xy, target_xy, grid, p), reached),
    )
