"""Any-angle shortcutting of a grid path (a measured deviation from the paper).

An 8-connected shortest path only moves in multiples of 45 degrees, so on a flat map a
path to a destination 20 degrees off the heading walks diagonally, then straight: up to
a few decimetres off the straight line, all of it displacement error. Shortcutting
replaces a run of path vertices by the straight segment between its ends whenever that
segment costs no more on the same map than the run it replaces (both measured the same
way, by sampling the cell cost along the segment). It never enters an impassable cell,
never raises the path's cost, and on a flat map gives the straight line.

``ModelConfig.path_smoothing = "none"`` keeps the paper's path (cell centres).
Written for one path; vmapped by the caller.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.walk import resample_polyline, walk_path

# a shortcut is taken when it costs at most this much more than the run it replaces: nearly
# collinear runs price within float rounding of their chord, and a tighter bound lets a
# 10 um change of the input decide between two polylines decimetres apart
SHORTCUT_RTOL = 1e-3


def path_vertices(path_cells, length, start_xy, end_xy, grid: GridConfig, n_max: int):
    """Polyline of a path: exact start, centres of the inner cells, exact end.

    path_cells [M, 2] int, length [] int. Returns (verts [n_max, 2] padded with the end
    point, n [] number of real vertices, fits [] bool: the path had at most n_max vertices).
    """
    m = path_cells.shape[0]
    n = jnp.maximum(length, 2)
    k = jnp.arange(n_max)
    cells = path_cells[jnp.minimum(k, m - 1)]
    verts = grid.centre_of(cells[:, 0], cells[:, 1]).astype(jnp.float32)
    verts = jnp.where((k == 0)[:, None], jnp.asarray(start_xy, jnp.float32), verts)
    verts = jnp.where((k >= n - 1)[:, None], jnp.asarray(end_xy, jnp.float32), verts)
    return verts, n, n <= n_max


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


def segment_cost(a, b, cost, grid: GridConfig, samples: int):
    """Cost of the straight segment a -> b: its length times the mean cost at ``samples``
    evenly spaced points (``sample_taps``, ``tap_cost``). a, b [..., 2] -> [...] (inf if it
    crosses a blocked cell)."""
    cells, w = sample_taps(a, b, grid, samples)
    c = tap_cost(cost.reshape(-1)[cells], w)  # [..., S]
    return jnp.linalg.norm(b - a, axis=-1) * jnp.mean(c, axis=-1)


def shortcut(verts, n, cost, grid: GridConfig, *, window: int = 24, samples: int = 12, passes: int = 2):
    """Greedy farthest-visible shortcutting. verts [V, 2], n [] real vertices, cost [H, W].

    Each pass looks ``window`` vertices ahead; a second pass over the kept vertices lets a
    long straight stretch collapse to one segment. Returns verts [V, 2]: the kept vertices
    in order, padded with the last one.
    """
    for _ in range(passes):
        verts, n = _shortcut_pass(verts, n, cost, grid, window, samples)
    return verts


def _shortcut_pass(verts, n, cost, grid: GridConfig, window: int, samples: int):
    V = verts.shape[0]
    edge = segment_cost(verts[:-1], verts[1:], cost, grid, samples)  # [V-1]
    # A path edge can graze a blocked cell at a corner (the exact start point lies on a
    # cell border); price such an edge as the grid path does (length x cost of the cell it
    # enters), so a run containing it keeps a finite cost to compare shortcuts against.
    ei, ej, _ = grid.cell_of(verts[1:])
    entered = jnp.linalg.norm(verts[1:] - verts[:-1], axis=-1) * cost[ei, ej]
    edge = jnp.where(jnp.isfinite(edge), edge, entered)
    edge = jnp.where(jnp.arange(V - 1) < n - 1, edge, 0.0)
    prefix = jnp.concatenate([jnp.zeros(1, edge.dtype), jnp.cumsum(edge)])  # [V]
    i = jnp.arange(V)[:, None]
    o = jnp.arange(1, window + 1)[None, :]
    j = jnp.minimum(i + o, V - 1)  # [V, window]
    direct = segment_cost(verts[i[:, 0]][:, None, :], verts[j], cost, grid, samples)  # [V, window]
    run = prefix[j] - prefix[i]
    ok = (i + o <= n - 1) & jnp.isfinite(direct) & (direct <= run * (1 + SHORTCUT_RTOL) + 1e-6)
    ok = ok | (o == 1)  # the path's own edge is always allowed
    far = jnp.minimum(i[:, 0] + jnp.max(jnp.where(ok, o, 1), axis=1), n - 1)  # [V]

    def step(cur, _):
        return far[cur], (verts[cur], cur)

    _, (kept, idx) = lax.scan(step, jnp.asarray(0), None, length=V)
    # after reaching the end the walk stays there (far[n-1] = n-1): padding repeats it
    n_kept = jnp.argmax(idx == n - 1) + 1
    return kept, n_kept


def shortcut_walk(path_cells, length, start_xy, end_xy, cost, grid: GridConfig, p: int, *, n_max: int = 96):
    """The shortcut path walked in p steps at uniform arc length: [p, 2].

    A path of more than ``n_max`` vertices keeps its cell-centre polyline (``walk_path``).
    """
    verts, n, fits = path_vertices(path_cells, length, start_xy, end_xy, grid, n_max)
    smooth = resample_polyline(shortcut(verts, n, cost, grid), p)
    return jnp.where(fits, smooth, walk_path(path_cells, length, start_xy, end_xy, grid, p))
