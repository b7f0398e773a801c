"""The any-angle shortcut for a batch (``path.smoothing.shortcut_walk`` vmapped after the
greedy descent), the same bits, without pricing shortcuts the walk never takes.

The old pass (``smoothing._shortcut_pass``) priced every (vertex, look-ahead) pair, 96 x 24
segments of 12 samples each (55k gathers per query and pass, two passes), although the
greedy walk only asks for the vertices it stands on. ``shortcut_pass`` walks the path and
prices only the look-aheads of the vertex each row stands on (24 segments per step), in a
``while_loop`` that stops when every row has reached its end. Paths of at most ``T_CELLS``
cells fit ``shortcut_walk``'s 96 vertices, so the shortcut always applies on the fast
layout; a batch that does not fit takes the old kernels (``per_agent_shortcut_paths``).

Dtypes: float32 points and costs, int32 vertex and flat cell indices (``B * H * W < 2**31``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.batch_walk import T_CELLS, cell_vertices, descend, resample
from pfmap_jax.path.smoothing import SHORTCUT_RTOL, sample_taps, shortcut_walk, tap_cost
from pfmap_jax.path.walk import extract_path


def _materialise(x):
    """``x`` itself, as its own kernel (a product reduction with 1: exact), so that XLA does
    not recompute its producers inside every consumer element (here: the vertex selects
    inside each of the 12 samples of every segment). Reduced over a leading axis of 2, so
    the kernel vectorises along x's own layout."""
    return jnp.prod(jnp.stack([x, jnp.ones_like(x)], axis=0), axis=0)


def _segment_cost(a, b, lookup, grid: GridConfig, samples: int):
    """``smoothing.segment_cost`` with the cost map read through ``lookup(flat)`` (a flat
    1-D gather instead of a batched 2-D one); the same arithmetic, the same bits."""
    cells, w = sample_taps(a, b, grid, samples)
    c = tap_cost(lookup(cells), w)  # [..., S]
    return jnp.linalg.norm(b - a, axis=-1) * jnp.mean(c, axis=-1)


def _edge_prefix(verts, n, lookup, grid: GridConfig, samples: int):
    """Per row: ``prefix`` [V] of ``smoothing._shortcut_pass`` (cumulative priced path edges)."""
    V = verts.shape[0]
    edge = _segment_cost(verts[:-1], verts[1:], lookup, grid, samples)  # [V-1]
    ei, ej, _ = grid.cell_of(verts[1:])
    entered = jnp.linalg.norm(verts[1:] - verts[:-1], axis=-1) * lookup(ei * grid.cols + ej)
    edge = jnp.where(jnp.isfinite(edge), edge, entered)
    edge = jnp.where(jnp.arange(V - 1) < n - 1, edge, 0.0)
    return jnp.concatenate([jnp.zeros(1, edge.dtype), jnp.cumsum(edge)])  # [V]


def _lookahead(cur, verts, window: int):
    """Per row: the look-ahead vertices of ``cur``: (a [1, 2], b [window, 2], j [window])."""
    V = verts.shape[0]
    j = jnp.minimum(cur + jnp.arange(1, window + 1), V - 1)
    return verts[cur][None, :], verts[j], j


def _far_from_costs(cur, a, b, j, c, w, prefix, n, window: int):
    """Per row: ``far[cur]`` of ``smoothing._shortcut_pass`` from the taps' costs c
    [window, S, 5] and weights w [window, S, 4] of cur's look-aheads (``sample_taps``)."""
    o = jnp.arange(1, window + 1)
    direct = jnp.linalg.norm(b - a, axis=-1) * jnp.mean(tap_cost(c, w), axis=-1)  # [window]
    run = prefix[j] - prefix[cur]
    ok = (cur + o <= n - 1) & jnp.isfinite(direct) & (direct <= run * (1 + SHORTCUT_RTOL) + 1e-6)
    ok = ok | (o == 1)
    return jnp.minimum(cur + jnp.max(jnp.where(ok, o, 1)), n - 1)


def own_buffer(x, live):
    """``x`` (a pytree of arrays) itself, as buffers of their own: behind a ``lax.cond`` on
    ``live``, a predicate that is always True but that XLA cannot fold, so XLA computes x once
    instead of fusing its producers into each consumer. (``lax.optimization_barrier`` does not
    do this on XLA:CPU: it is expanded before fusion.)"""
    return lax.cond(live, lambda a: a, lambda a: jax.tree.map(jnp.zeros_like, a), x)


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
    live = jnp.any(n > 0)  # always (n >= 2), unknown to XLA
    # the cost map as a buffer of its own: XLA otherwise fuses its producers (the map, softplus,
    # selects) into the edge gathers below and recomputes them at every sample point (9 ms of a
    # pfmap_plus chunk of 512)
    flat_cost = own_buffer(cost.reshape(-1), live)  # [B * H * W]
    base = jnp.arange(B, dtype=jnp.int32) * hw

    def lookup_for(b0):
        # the flat indices as their own (vectorised) kernel, the gather a plain indexed load
        return lambda flat: flat_cost.at[_materialise(b0 + flat)].get(mode="promise_in_bounds")

    prefix = jax.vmap(lambda v, nn, b0: _edge_prefix(v, nn, lookup_for(b0), grid, samples))(verts, n, base)

    def far(cur):
        a, b, j = jax.vmap(lambda cu, v: _lookahead(cu, v, window))(cur, verts)
        cells, w = jax.vmap(lambda aa, bb: sample_taps(aa, bb, grid, samples))(a, b)
        c = _gather_apart(flat_cost, base[:, None, None, None] + cells, live)  # [B, window, S, 5]
        return jax.vmap(lambda cu, aa, bb, jj, cc, ww, pr, nn: _far_from_costs(cu, aa, bb, jj, cc, ww, pr, nn,
                                                                               window))(cur, a, b, j, c, w, prefix, n)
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


def batch_shortcut(verts, n, cost, grid: GridConfig, *, window: int = 24, samples: int = 12, passes: int = 2):
    """``smoothing.shortcut`` for a batch: verts [B, V, 2], n [B], cost [B, H, W] -> [B, V, 2]."""
    for _ in range(passes):
        verts, n = shortcut_pass(verts, n, cost, grid, window, samples)
    return verts


def per_agent_shortcut_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int):
    def one(d, c, s_xy, t_xy):
        si, sj, _ = grid.cell_of(s_xy)
        ti, tj, _ = grid.cell_of(t_xy)
        cells, length, reached = extract_path(d, c, jnp.stack([si, sj]), jnp.stack([ti, tj]), cell=grid.cell)
        return shortcut_walk(cells, length, s_xy, t_xy, c, grid, p), reached

    return jax.vmap(one)(dist, cost, start_xy, target_xy)


def batch_shortcut_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Descent + any-angle shortcut + walk for a batch (``model._shortcut_path``):
    -> (traj [B, p, 2], reached [B]), the same bits as ``extract_path`` + ``shortcut_walk``
    vmapped. Paths of at most ``t_cells`` cells fit ``shortcut_walk``'s 96 vertices, so the
    shortcut always applies here; longer ones send the batch to the old kernels."""
    cells, length, reached, fallback = descend(dist, cost, start_xy, target_xy, grid, t_cells)

    def fast():
        verts = cell_vertices(cells, length, start_xy, target_xy, grid, t_cells)  # [B, T, 2]
        n = jnp.maximum(length, 2)
        return resample(batch_shortcut(verts, n, cost, grid), p), reached

    return lax.cond(fallback, lambda: per_agent_shortcut_paths(dist, cost, start_xy, target_xy, grid, p), fast)
