"""Any-angle shortcutting of a batch of cell paths (a measured deviation from the paper).

An 8-connected shortest path only moves in multiples of 45 degrees, so on a flat map a
path to a destination 20 degrees off the heading walks diagonally, then straight: up to
a few decimetres off the straight line, all of it displacement error. Shortcutting
replaces a run of path vertices by the straight segment between its ends whenever that
segment costs no more on the same map than the run it replaces (both measured the same
way, by sampling the cost along the segment, bilinear between cell centres). It never enters an impassable cell,
never raises the path's cost, and on a flat map gives the straight line.
``ModelConfig.path_smoothing = "none"`` keeps the paper's path (cell centres).

One pass (``shortcut_pass``) is a greedy farthest-visible walk: from the vertex a row
stands on, the farthest of the next ``window`` vertices whose straight segment costs no
more than the path run to it, priced only for the vertex each row stands on (``window``
segments of ``samples`` cost samples per step), in a ``while_loop`` that stops when every
row has reached its end. A second pass over the kept vertices lets a long straight
stretch collapse to one segment.

Shapes: verts [B, V, 2] float32 (padded with the last vertex), n [B] int32 real vertices,
cost [B, H, W] float32 per metre (``inf`` impassable); flat cell indices int32
(``B * H * W < 2**31``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig, materialise
from pfmap_jax.path.walk import T_CELLS, cell_vertices, descend_points, resample, walk_cells

N_MAX = 96  # vertices a shortcut path may have (a longer one keeps its cell-centre polyline)
# a shortcut is taken when it costs at most this much more than the run it replaces: nearly
# collinear runs price within float rounding of their chord, and a tighter bound lets a
# 10 um change of the input decide between two polylines decimetres apart
SHORTCUT_RTOL = 1e-3


def sample_taps(a, b, grid: GridConfig, samples: int):
    """The cost reads of ``samples`` evenly spaced points on each segment a -> b.

    a, b [..., 2] -> (cells [..., S, 5] int32 flat cell indices: the cell holding the point,
    then the four cells whose centres surround it; weights [..., S, 4] of those four, bilinear
    in the point's position, so that a segment's price moves continuously with its ends)."""
    t = (jnp.arange(samples, dtype=jnp.float32) + 0.5) / samples  # [S]
    pts = a[..., None, :] + (b - a)[..., None, :] * t[:, None]  # [..., S, 2]
    i, j, _ = grid.cell_of(pts)
    u = (pts[..., 0] - grid.x_min) / grid.cell - 0.5
    v = (pts[..., 1] - grid.y_min) / grid.cell - 0.5
    i0, j0 = jnp.floor(u), jnp.floor(v)
    fu, fv = u - i0, v - j0
    i0 = i0.astype(jnp.int32)
    j0 = j0.astype(jnp.int32)
    ii = jnp.clip(jnp.stack([i0, i0, i0 + 1, i0 + 1], -1), 0, grid.rows - 1)
    jj = jnp.clip(jnp.stack([j0, j0 + 1, j0, j0 + 1], -1), 0, grid.cols - 1)
    w = jnp.stack([(1 - fu) * (1 - fv), (1 - fu) * fv, fu * (1 - fv), fu * fv], -1)
    cells = jnp.concatenate([(i * grid.cols + j)[..., None], ii * grid.cols + jj], -1)
    return cells, w


def tap_cost(c, w):
    """Cost at sample points from their taps' costs c [..., 5] and weights w [..., 4] ->
    [...]: +inf where the point's own cell is impassable (a shortcut never enters one), else
    the bilinear blend, an impassable corner read as the point's own cell."""
    near = c[..., 0]
    corners = jnp.where(jnp.isfinite(c[..., 1:]), c[..., 1:], near[..., None])
    return jnp.where(jnp.isfinite(near), jnp.sum(w * corners, -1), jnp.inf)


def segment_cost(a, b, lookup, grid: GridConfig, samples: int):
    """Cost of the straight segments a -> b: their length times the mean cost at ``samples``
    evenly spaced points (``sample_taps``, ``tap_cost``), the cost map read through
    ``lookup(flat cell index)``. a, b [..., 2] -> [...] (inf if a segment crosses a blocked cell)."""
    cells, w = sample_taps(a, b, grid, samples)
    return jnp.linalg.norm(b - a, axis=-1) * jnp.mean(tap_cost(lookup(cells), w), axis=-1)


def _edge_prefix(verts, n, lookup, grid: GridConfig, samples: int):
    """Per row: the cumulative priced path edges, prefix [V]."""
    V = verts.shape[0]
    edge = segment_cost(verts[:-1], verts[1:], lookup, grid, samples)  # [V-1]
    # A path edge can graze a blocked cell at a corner (the exact start point lies on a
    # cell border); price such an edge as the grid path does (length x cost of the cell it
    # enters), so a run containing it keeps a finite cost to compare shortcuts against.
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
    """Per row: the farthest allowed look-ahead of ``cur`` from the taps' costs c [window, S, 5]
    and weights w [window, S, 4] of its look-aheads (``sample_taps``): the path's own edge
    always, a shortcut when it costs no more than the run it replaces (within ``SHORTCUT_RTOL``)."""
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


def shortcut_pass(verts, n, cost, grid: GridConfig, window: int = 24, samples: int = 12, grid_of=None):
    """One greedy farthest-visible pass: verts [B, V, 2], n [B], cost [G, H, W] ->
    (kept [B, V, 2], n_kept [B]): the kept vertices in order, padded with the last one.
    ``grid_of`` [B] int32: the cost grid of each path (default: path b on grid b, G = B).

    A row that has reached its last vertex stays there and writes it again, which is the
    padding.
    """
    B, V, _ = verts.shape
    hw = grid.rows * grid.cols
    verts = materialise(verts)
    live = jnp.any(n > 0)  # always (n >= 2), unknown to XLA
    # the cost map as a buffer of its own: XLA otherwise fuses its producers (the map, softplus,
    # selects) into the edge gathers below and recomputes them at every sample point
    flat_cost = own_buffer(cost.reshape(-1), live)  # [B * H * W]
    base = (jnp.arange(B, dtype=jnp.int32) if grid_of is None else grid_of) * hw

    def lookup_for(b0):
        # the flat indices as their own (vectorised) kernel, the gather a plain indexed load
        return lambda flat: flat_cost.at[materialise(b0 + flat)].get(mode="promise_in_bounds")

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


def batch_shortcut(verts, n, cost, grid: GridConfig, *, window: int = 24, samples: int = 12, passes: int = 2,
                   grid_of=None):
    """``passes`` shortcut passes, each looking ``window`` vertices ahead with ``samples`` cost
    samples per segment: verts [B, V, 2], n [B] (>= 2), cost [G, H, W], grid_of [B] (see
    ``shortcut_pass``) -> [B, V, 2]."""
    for _ in range(passes):
        verts, n = shortcut_pass(verts, n, cost, grid, window, samples, grid_of)
    return verts


def batch_shortcut_paths(dist, cost, start_xy, target_xy, grid: GridConfig, p: int, t_cells: int = T_CELLS):
    """Greedy descent + any-angle shortcut + walk for a batch: dist, cost [B, H, W], start_xy,
    target_xy [B, 2] -> (traj [B, p, 2], reached [B]). A path of more than ``N_MAX`` vertices
    keeps its cell-centre polyline. Paths of at most ``t_cells`` cells fit ``N_MAX``; a batch
    with a longer one runs the descent at full length."""
    def walked(cells, length, reached):
        t = cells.shape[1]
        n = jnp.maximum(length, 2)
        if t <= N_MAX:  # every path fits
            verts = cell_vertices(cells, length, start_xy, target_xy, grid, t)  # [B, T, 2]
            return resample(batch_shortcut(verts, n, cost, grid), p), reached
        fits = n <= N_MAX
        verts = cell_vertices(cells, length, start_xy, target_xy, grid, N_MAX)
        smooth = resample(batch_shortcut(verts, jnp.where(fits, n, 2), cost, grid), p)
        return jnp.where(fits[:, None, None], smooth, walk_cells(cells, length, start_xy, target_xy, grid, p)), reached

    cells, length, reached, long = descend_points(dist, cost, start_xy, target_xy, grid, t_cells)
    full = lambda: walked(*descend_points(dist, cost, start_xy, target_xy, grid, grid.rows * grid.cols)[:3])  # noqa: E731
    return lax.cond(long, full, lambda: walked(cells, length, reached))
