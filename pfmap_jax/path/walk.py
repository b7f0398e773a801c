"""From converged distances to a trajectory: greedy descent and the arc-length walk.

``extract_path`` follows the cheapest neighbour from the start cell down to the target;
``walk_path`` turns the cell path into ``p`` points at uniform arc length (exact start
and destination points at the ends, cell centres between). Written for ONE grid.

Fallback: when the target is unreachable or the start cell is impassable,
``extract_path`` returns the start cell alone (``length = 1``, ``reached = False``), which
``walk_path`` turns into the straight line from the start point to the end point walked
in ``p`` steps.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import OFFSETS, step_lengths


class _DescentCarry(NamedTuple):
    buf: jax.Array  # [H*W, 2] int32
    k: jax.Array  # [] int32  cells written so far
    cur: jax.Array  # [2] int32


@functools.partial(jax.jit, static_argnames=("cell",))
def extract_path(dist, cost, start_ij, target_ij, *, cell: float = 0.2):
    """Greedy descent on converged distances from ``start_ij`` to ``target_ij``.

    dist [H, W], cost [H, W], start_ij [2], target_ij [2] int.
    Returns (cells [H*W, 2] int32 (i, j), length [] int32, reached [] bool): ``cells[:length]``
    is the path from start to target inclusive; entries past ``length`` repeat the last cell.
    If the start cell is impassable or ``dist[start]`` is ``inf``: ``reached = False`` and the
    path is the start cell alone (``length = 1``).
    """
    h, w = dist.shape
    n = h * w
    start_ij = jnp.asarray(start_ij, jnp.int32)
    target_ij = jnp.asarray(target_ij, jnp.int32)
    ok = jnp.isfinite(dist[start_ij[0], start_ij[1]]) & jnp.isfinite(cost[start_ij[0], start_ij[1]])
    offsets = jnp.asarray(OFFSETS)
    lengths = jnp.asarray(step_lengths(cell))

    def cond(c: _DescentCarry):
        return ok & jnp.any(c.cur != target_ij) & (c.k < n)

    def body(c: _DescentCarry):
        nbr = c.cur + offsets  # [8, 2]
        inside = (nbr[:, 0] >= 0) & (nbr[:, 0] < h) & (nbr[:, 1] >= 0) & (nbr[:, 1] < w)
        ni, nj = jnp.clip(nbr[:, 0], 0, h - 1), jnp.clip(nbr[:, 1], 0, w - 1)
        vals = jnp.where(inside, lengths * cost[ni, nj] + dist[ni, nj], jnp.inf)  # [8]
        nxt = nbr[jnp.argmin(vals)]
        return _DescentCarry(c.buf.at[c.k].set(nxt), c.k + 1, nxt)

    buf0 = jnp.zeros((n, 2), jnp.int32).at[0].set(start_ij)
    out = lax.while_loop(cond, body, _DescentCarry(buf0, jnp.array(1, jnp.int32), start_ij))
    reached = ok & jnp.all(out.cur == target_ij)
    length = jnp.where(ok, out.k, 1)
    last = out.buf[length - 1]
    cells = jnp.where((jnp.arange(n) < length)[:, None], out.buf, last)
    return cells, length, reached


def _safe_norm(v):
    """Euclidean norm over the last axis with a finite gradient at 0."""
    sq = jnp.sum(v * v, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def resample_polyline(verts, p: int):
    """Points at arc fractions 1/p .. p/p along a polyline. verts [M, 2] -> [p, 2].

    Zero-length segments are allowed (padding). The last point is ``verts[-1]`` exactly; a
    zero-length polyline gives ``verts[0]`` everywhere. Differentiable in ``verts`` almost everywhere.
    """
    seg = _safe_norm(verts[1:] - verts[:-1])  # [M-1]
    s = jnp.concatenate([jnp.zeros((1,), verts.dtype), jnp.cumsum(seg)])  # [M]
    total = s[-1]
    t = total * (jnp.arange(1, p + 1, dtype=verts.dtype) / p)  # [p]
    # First vertex with s >= t: then s[idx-1] < t <= s[idx], a segment of positive length.
    idx = jnp.clip(jnp.searchsorted(s, t, side="left"), 1, verts.shape[0] - 1)  # [p]
    s0, s1 = s[idx - 1], s[idx]
    span = s1 - s0
    frac = jnp.where(span > 0, (t - s0) / jnp.where(span > 0, span, 1.0), 1.0)[:, None]
    pts = (1.0 - frac) * verts[idx - 1] + frac * verts[idx]
    # Exact end point (no rounding from the interpolation). A zero-length polyline has all
    # vertices equal, so it needs no special case.
    return pts.at[-1].set(verts[-1])


@functools.partial(jax.jit, static_argnames=("grid", "p"))
def walk_path(path_cells, length, start_xy, end_xy, grid: GridConfig, p: int):
    """The path walked in ``p`` steps at uniform arc length.

    path_cells [M, 2] int (i, j), length [] int (>= 1), start_xy [2], end_xy [2] agent frame.
    The polyline is ``start_xy``, the centres of ``path_cells[1:length-1]``, ``end_xy`` (the
    start and end cells are replaced by the exact points). Returns [p, 2], the points at arc
    fractions 1/p .. p/p (the last is ``end_xy``); all ``start_xy`` for a zero-length polyline.
    """
    m = path_cells.shape[0]
    start_xy = jnp.asarray(start_xy, jnp.float32)
    end_xy = jnp.asarray(end_xy, jnp.float32)
    n_vert = jnp.maximum(length, 2)
    k = jnp.arange(m + 1)
    cells = path_cells[jnp.minimum(k, m - 1)]
    centres = grid.centre_of(cells[:, 0], cells[:, 1]).astype(jnp.float32)  # [M+1, 2]
    verts = jnp.where((k == 0)[:, None], start_xy, centres)
    verts = jnp.where((k >= n_vert - 1)[:, None], end_xy, verts)
    return resample_polyline(verts, p)
