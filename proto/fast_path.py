"""Faster path stage for a batch (greedy descent + walk, and the any-angle shortcut), with
the same bits as ``shortest_path.extract_path`` + ``walk_path`` and ``smoothing.shortcut_walk``
vmapped. Prototype for issue 14 (item 4); self-contained, imports the package's helpers.

Old kernels under ``jax.vmap`` (XLA:CPU):

* ``extract_path``: a ``while_loop`` over the path, each step gathering 8 neighbours per
  query and writing the next cell into an ``[H*W, 2]`` buffer by a batched scatter, and then
  ``walk_path`` turned all ``H*W + 1`` buffer rows into vertices, their ``H*W`` segment
  lengths, a cumulative sum and a ``searchsorted`` per query: ~630 rows of work for paths
  of ~13 cells.
* ``shortcut_walk`` (pfmap_plus) priced every (vertex, look-ahead) pair, 96 x 24 segments
  of 12 samples each (55k gathers per query and pass, two passes), although the greedy
  walk only ever asks for the vertices it stands on.

New:

* ``successors``: the greedy step of every cell at once (8 shifted arrays, first minimum):
  dense, vector-friendly. Following it from the start cell is one gather per step for the
  whole batch, written into a ``[B, T]`` buffer (T = 64) at a common column.
* ``walk_cells``: the same polyline and the same resampling on those T cells. Bit for bit:
  XLA:CPU's cumulative sum is blocked (16 wide) with the block of a prefix fixed by its
  index, and the polyline is constant past its end, so the prefixes and the total over
  T segments equal those over H*W; ``searchsorted(s, t)`` on a non-decreasing ``s`` is
  ``sum(s < t)``.
* ``fast_shortcut``: each pass walks the path greedily and prices only the look-aheads of
  the vertex it stands on (24 segments per step), in a ``while_loop`` that stops when
  every row has reached its end.
* A path longer than T (or a non-finite start or end point) anywhere in the batch sends
  the whole batch through the old kernels (``lax.cond``), so every output stays exact.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.shortest_path import (OFFSETS, PathResult, cell_cost, distance_to_target, extract_path,
                                     step_lengths, walk_path)
from pfmap_jax.smoothing import segment_cost, shortcut_walk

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
    """``x * x`` rounded alone and materialised (see ``fast_map._squares``): a product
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


def _old_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int):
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


def fast_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Greedy descent + walk for a batch: dist, cost [B, H, W], start_xy, target_xy [B, 2]
    -> (traj [B, p, 2], reached [B]), the same bits as ``extract_path`` + ``walk_path``
    vmapped (``bench._paths``)."""
    cells, length, reached, fallback = descend(dist, cost, start_xy, target_xy, grid, t_cells)
    return lax.cond(
        fallback,
        lambda: _old_paths(dist, cost, start_xy, target_xy, grid, p),
        lambda: (walk_cells(cells, length, start_xy, target_xy, grid, p), reached),
    )


# ----------------------------------------------------------------------------- shortcut


def _materialise(x):
    """``x`` itself, as its own kernel (a product reduction with 1: exact), so that XLA does
    not recompute its producers inside every consumer element (here: the vertex selects
    inside each of the 12 samples of every segment). Reduced over a leading axis of 2, so
    the kernel vectorises along x's own layout."""
    return jnp.prod(jnp.stack([x, jnp.ones_like(x)], axis=0), axis=0)


def _segment_cost(a, b, lookup, grid: GridConfig, samples: int):
    """``smoothing.segment_cost`` with the cost map read through ``lookup(i, j)`` (a flat
    1-D gather instead of a batched 2-D one); the same arithmetic, the same bits."""
    t = (jnp.arange(samples, dtype=jnp.float32) + 0.5) / samples  # [S]
    pts = a[..., None, :] + (b - a)[..., None, :] * t[:, None]  # [..., S, 2]
    i, j, _ = grid.cell_of(pts)
    c = lookup(i, j)  # [..., S]
    return jnp.linalg.norm(b - a, axis=-1) * jnp.mean(c, axis=-1)


def _edge_prefix(verts, n, lookup, grid: GridConfig, samples: int):
    """Per row: ``prefix`` [V] of ``smoothing._shortcut_pass`` (cumulative priced path edges)."""
    V = verts.shape[0]
    edge = _segment_cost(verts[:-1], verts[1:], lookup, grid, samples)  # [V-1]
    ei, ej, _ = grid.cell_of(verts[1:])
    entered = jnp.linalg.norm(verts[1:] - verts[:-1], axis=-1) * lookup(ei, ej)
    edge = jnp.where(jnp.isfinite(edge), edge, entered)
    edge = jnp.where(jnp.arange(V - 1) < n - 1, edge, 0.0)
    return jnp.concatenate([jnp.zeros(1, edge.dtype), jnp.cumsum(edge)])  # [V]


def _lookahead(cur, verts, window: int):
    """Per row: the look-ahead vertices of ``cur``: (a [1, 2], b [window, 2], j [window])."""
    V = verts.shape[0]
    j = jnp.minimum(cur + jnp.arange(1, window + 1), V - 1)
    return verts[cur][None, :], verts[j], j


def _sample_cells(a, b, grid: GridConfig, samples: int):
    """Per row: the flat cells of ``segment_cost``'s sample points on a -> b. [..., S] int32."""
    t = (jnp.arange(samples, dtype=jnp.float32) + 0.5) / samples  # [S]
    pts = a[..., None, :] + (b - a)[..., None, :] * t[:, None]  # [..., S, 2]
    i, j, _ = grid.cell_of(pts)
    return i * grid.cols + j


def _far_from_costs(cur, a, b, j, c, prefix, n, window: int):
    """Per row: ``far[cur]`` of ``smoothing._shortcut_pass`` from the sampled costs c
    [window, S] of cur's look-aheads (the old [V, window] table's row ``cur``)."""
    o = jnp.arange(1, window + 1)
    direct = jnp.linalg.norm(b - a, axis=-1) * jnp.mean(c, axis=-1)  # [window]
    run = prefix[j] - prefix[cur]
    ok = (cur + o <= n - 1) & jnp.isfinite(direct) & (direct <= run * (1 + 1e-5) + 1e-6)
    ok = ok | (o == 1)
    return jnp.minimum(cur + jnp.max(jnp.where(ok, o, 1)), n - 1)


def _gather_apart(flat, idx, live):
    """``flat[idx]`` in a kernel of its own: behind a ``lax.cond`` on a predicate XLA cannot
    fold (``live``, always True here), so the index arithmetic stays a vectorised loop of its
    own instead of scalar code inside the gather."""
    return lax.cond(live, lambda i: flat.at[i].get(mode="promise_in_bounds"),
                    lambda i: jnp.zeros(i.shape, flat.dtype), idx)


def shortcut_pass(verts, n, cost, grid: GridConfig, window: int = 24, samples: int = 12):
    """``smoothing._shortcut_pass`` for a batch: verts [B, V, 2], n [B], cost [B, H, W] ->
    (kept [B, V, 2], n_kept [B]), the same bits.

    The old pass priced all V x window shortcuts and then walked ``far``; here the walk is a
    ``while_loop`` over the batch that prices only the vertex each row stands on, until
    every row has reached its last vertex (a row that has stays there: ``far[n-1] = n-1``,
    and it writes its last vertex, which is what the old padding repeats).
    """
    B, V, _ = verts.shape
    hw = grid.rows * grid.cols
    verts = _materialise(verts)
    flat_cost = cost.reshape(-1)  # [B * H * W]
    base = jnp.arange(B, dtype=jnp.int32) * hw

    def lookup_for(b0):
        # the flat indices as their own (vectorised) kernel, the gather a plain indexed load
        return lambda i, j: flat_cost.at[_materialise(b0 + i * grid.cols + j)].get(mode="promise_in_bounds")

    prefix = jax.vmap(lambda v, nn, b0: _edge_prefix(v, nn, lookup_for(b0), grid, samples))(verts, n, base)
    live = jnp.any(n > 0)  # always (n >= 2), unknown to XLA

    def far(cur):
        a, b, j = jax.vmap(lambda cu, v: _lookahead(cu, v, window))(cur, verts)
        idx = base[:, None, None] + jax.vmap(lambda aa, bb: _sample_cells(aa, bb, grid, samples))(a, b)
        c = _gather_apart(flat_cost, idx, live)  # [B, window, S]
        return jax.vmap(lambda cu, aa, bb, jj, cc, pr, nn: _far_from_costs(cu, aa, bb, jj, cc, pr, nn, window))(
            cur, a, b, j, c, prefix, n)
    last = jnp.take_along_axis(verts, (n - 1)[:, None, None], axis=1)  # [B, 1, 2]
    kept0 = jnp.broadcast_to(last, (B, V, 2))
    rows = jnp.arange(B)

    def cond(c):
        s, cur, kept, n_kept = c
        return jnp.any(cur != n - 1) & (s < V)

    def body(c):
        s, cur, kept, n_kept = c
        kept = lax.dynamic_update_slice(kept, verts[rows, cur][:, None, :], (0, s, 0))
        nxt = far(cur)
        n_kept = jnp.where((cur != n - 1) & (nxt == n - 1), s + 2, n_kept)
        return s + 1, nxt, kept, n_kept

    init = (jnp.array(0, jnp.int32), jnp.zeros(B, jnp.int32), kept0, jnp.full(B, 1, jnp.int32))
    _, _, kept, n_kept = lax.while_loop(cond, body, init)
    return kept, n_kept


def fast_shortcut(verts, n, cost, grid: GridConfig, *, window: int = 24, samples: int = 12, passes: int = 2):
    """``smoothing.shortcut`` for a batch: verts [B, V, 2], n [B], cost [B, H, W] -> [B, V, 2]."""
    for _ in range(passes):
        verts, n = shortcut_pass(verts, n, cost, grid, window, samples)
    return verts


def _old_shortcut_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int):
    def one(d, c, s_xy, t_xy):
        si, sj, _ = grid.cell_of(s_xy)
        ti, tj, _ = grid.cell_of(t_xy)
        cells, length, reached = extract_path(d, c, jnp.stack([si, sj]), jnp.stack([ti, tj]), cell=grid.cell)
        return shortcut_walk(cells, length, s_xy, t_xy, c, grid, p), reached

    return jax.vmap(one)(dist, cost, start_xy, target_xy)


def fast_shortcut_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Descent + any-angle shortcut + walk for a batch (``model._shortcut_path``):
    -> (traj [B, p, 2], reached [B]), the same bits as ``extract_path`` + ``shortcut_walk``
    vmapped. Paths of at most ``t_cells`` cells fit ``shortcut_walk``'s 96 vertices, so the
    shortcut always applies here; longer ones send the batch to the old kernels."""
    cells, length, reached, fallback = descend(dist, cost, start_xy, target_xy, grid, t_cells)

    def fast():
        verts = cell_vertices(cells, length, start_xy, target_xy, grid, t_cells)  # [B, T, 2]
        n = jnp.maximum(length, 2)
        return resample(fast_shortcut(verts, n, cost, grid), p), reached

    return lax.cond(fallback, lambda: _old_shortcut_paths(dist, cost, start_xy, target_xy, grid, p), fast)


# ----------------------------------------------------------------------------- predictor


@functools.partial(jax.jit, static_argnames=("cfg",))
def fast_predict_chunk(params, cfg, q: dict, cand, cand_mask):
    """``model.predict_chunk`` with the fast map and path stages: q fields [B, ...], cand
    [B, k, p, 2], cand_mask [B, k] -> ``model.Prediction`` [B, ...], the same bits.

    ``cfg`` is a ``model.ModelConfig`` (static). The relaxation is the package's
    ``distance_to_target`` under ``jax.vmap`` (its batch rule), unchanged.
    """
    from pfmap_jax.model import Prediction

    from fast_map import fast_query_maps

    mcfg = cfg.map
    g, p = mcfg.grid, mcfg.horizon
    dest, fm = fast_query_maps(params, mcfg, q, cand, cand_mask)
    start = q["obs"][:, -1]
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, params.cost_scale, temperature=cfg.cost_temperature,
                                            floor=cfg.cost_floor))(fm.weights, fm.passable)
    ti, tj, _ = g.cell_of(dest)
    dist, iters = jax.vmap(lambda c, t: distance_to_target(c, t, cell=g.cell))(cost, jnp.stack([ti, tj], -1))
    if cfg.path_smoothing == "shortcut":
        traj, reached = fast_shortcut_paths(dist, cost, start, dest, g, p)
    else:
        traj, reached = fast_paths(dist, cost, start, dest, g, p)
    return Prediction(traj, dest, reached, fm.target_inside, iters)
