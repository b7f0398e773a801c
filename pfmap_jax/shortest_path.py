"""Shortest path through the probabilistic feature map (paper section 3.3, METHOD.md s.5).

The predicted trajectory is the cheapest 8-connected path from the agent's cell to the
destination cell, walked in ``p`` steps. Everything here is written for ONE grid and
vmapped once at the boundary (``batched_shortest_path``).

Cost transform (``cell_cost``)
------------------------------
The cost of *entering* cell ``b`` is::

    c(w_b) = floor + scale * softplus(-w_b / temperature)      (defaults 0.05, 1.0, 10.0)

and the step from cell ``a`` into its 8-neighbour ``b`` costs ``|a - b| * c(w_b)`` with
``|a - b|`` in metres (``cell`` or ``cell * sqrt(2)``). Why this form:

* smooth, positive and strictly decreasing in ``w`` (``d c / d w = -scale/temperature *
  sigmoid(-w/temperature) < 0``);
* bounded below by ``floor > 0``, so even a path through very likely cells pays for its
  length and the shortest of equally likely paths wins;
* well scaled for the map's range ``w in [-50, 100]``: ``c(-50) ~ 5.05``, ``c(-10) ~ 1.36``,
  ``c(5) ~ 0.52`` (the initial weight), ``c(25) ~ 0.13``, ``c(35) ~ 0.08`` (a first-candidate
  visit), ``c(100) ~ 0.05``; it grows only linearly for very negative weights, so nothing
  overflows, and ``+inf`` (the destination cell) gives exactly ``floor``;
* only ``scale / floor`` changes which path wins (the total cost is homogeneous), so
  ``scale`` is the single array leaf to tune; ``temperature`` and ``floor`` are keywords.

Impassable cells (``passable`` False, weight ``-inf`` or NaN) cost ``+inf``: they cannot be
entered. A path may still *leave* such a cell, but ``extract_path`` reports ``reached=False``
when the start cell is impassable (the caller decides what to do; see the fallback below).

Distances (``distance_to_target``) are Bellman-Ford / value iteration on shifted arrays,
run with ``lax.while_loop`` until no value changes (bounded by ``H*W`` sweeps). Because every
step costs ``> 0``, greedy descent on the converged distances (``extract_path``) strictly
decreases ``dist`` and follows a shortest path.

Fallback: when the target is unreachable or the start cell is impassable, ``extract_path``
returns the start cell alone (``length = 1``, ``reached = False``), which ``walk_path`` turns
into the straight line from the start point to the end point walked in ``p`` steps.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.threads import default_workers, map_chunks

# The 8-neighbourhood as (di, dj) offsets; index d is shared by every function here.
OFFSETS = np.array(
    [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int32
)  # [8, 2]
STEP_UNITS = np.hypot(OFFSETS[:, 0], OFFSETS[:, 1])  # [8] in cells


def step_lengths(cell: float) -> np.ndarray:
    """Step lengths in metres per direction (host constant, float32). -> [8]"""
    return (cell * STEP_UNITS).astype(np.float32)

DEFAULT_TEMPERATURE = 10.0
DEFAULT_FLOOR = 0.05


class PathResult(NamedTuple):
    """Output of ``shortest_path_predict`` (leading ``[B]`` when batched)."""

    traj: jax.Array  # [p, 2] predicted positions, agent frame
    reached: jax.Array  # [] bool  the path reached the target (False: straight-line fallback)
    iterations: jax.Array  # [] int32  Bellman-Ford sweeps until convergence


def impassable_mask(weights, passable):
    """Cells that cannot be entered. weights [H, W], passable [H, W] bool -> [H, W] bool."""
    return (~passable) | jnp.isneginf(weights) | jnp.isnan(weights)


def cell_cost(
    weights,
    passable,
    scale,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
    blocked: float = float("inf"),
):
    """Per-cell entering cost (per metre). weights [H, W], passable [H, W] bool -> [H, W].

    ``floor + scale * softplus(-w / temperature)``; impassable cells get ``blocked``
    (``+inf`` for the hard path; ``soft_path`` passes a large finite number). ``scale`` is an
    array leaf (``[]``). Weights are clipped to +-1e4 before the transform so ``+-inf`` give
    finite values and finite gradients (``+inf`` -> exactly ``floor``).
    """
    w = jnp.clip(jnp.nan_to_num(weights, nan=0.0), -1e4, 1e4)
    c = floor + scale * jax.nn.softplus(-w / temperature)
    return jnp.where(impassable_mask(weights, passable), blocked, c)


def shift_from(x, di: int, dj: int, fill):
    """``out[i, j] = x[i + di, j + dj]`` (``fill`` outside the grid). x [H, W] -> [H, W]."""
    h, w = x.shape
    padded = jnp.pad(x, 1, constant_values=fill)
    return lax.dynamic_slice(padded, (1 + di, 1 + dj), (h, w))


def neighbour_step_values(dist, cost, cell: float, fill):
    """For every cell a and direction d: ``|d| * cost[a+d] + dist[a+d]``. -> [8, H, W]."""
    lengths = step_lengths(cell)
    out = []
    for d, (di, dj) in enumerate(OFFSETS):
        c_b = shift_from(cost, int(di), int(dj), fill)
        v_b = shift_from(dist, int(di), int(dj), fill)
        out.append(lengths[d] * c_b + v_b)
    return jnp.stack(out)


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


def _distance_one(cost, target_ij, cell: float):
    """The single-grid value iteration (the definition; see ``distance_to_target``)."""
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
#   sweep count, see below) and relaxed in sub-blocks of ``_SUB_BLOCK`` grids, so a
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

_SUB_BLOCK = 128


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
    (1-based) index of its first sweep that changed nothing. x [H, W, b], active/count [b]."""

    def cond(c):
        return jnp.any(c[1]) & (c[3] < stop)

    def body(c):
        x, active, count, n = c
        nx = sweep(x)
        changed = jnp.any(nx != x, axis=(0, 1))  # [b]
        return nx, active & changed, jnp.where(active, n + 1, count), n + 1

    return lax.while_loop(cond, body, (x, active, count, n))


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


def _distance_batched(cost, target_ij, cell: float, sub_block: int = _SUB_BLOCK):
    """Batched ``_distance_one``. cost [B, H, W], target_ij [B, 2] -> ([B, H, W], [B]).

    Costs that are all >= 0 (every map ``cell_cost`` makes) take the fast sub-block path;
    anything else (NaN, negative costs, which may not converge within the H*W cap) takes
    the plain vmapped loop, so results stay identical to it for every input.
    """
    plain = jax.vmap(lambda c, t: _distance_one(c, t, cell))
    return lax.cond(jnp.all(cost >= 0), lambda c, t: _distance_fast(c, t, cell, sub_block), plain, cost, target_ij)


def _distance_fast(cost, target_ij, cell: float, sub_block: int = _SUB_BLOCK):
    """``_distance_batched`` for non-negative costs (see the comment above ``_SUB_BLOCK``)."""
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
    """``_distance_one`` for one cell size, with the fast batch rule attached."""
    return with_batch_rule(lambda c, t: _distance_one(c, t, cell),
                           lambda c, t: _distance_batched(c, t, cell, sub_block))


@functools.partial(jax.jit, static_argnames=("cell", "sub_block"))
def distance_to_target(cost, target_ij, *, cell: float = 0.2, sub_block: int = _SUB_BLOCK):
    """Cost-to-go to ``target_ij`` from every cell, by value iteration until convergence.

    cost [H, W] entering cost per metre (``+inf`` impassable), target_ij [2] int.
    Returns (dist [H, W], iterations [] int32): ``dist = +inf`` where the target cannot be
    reached; ``dist[target] = 0``. ``iterations`` counts sweeps including the final one that
    changed nothing (at most ``H*W``). Under ``jax.vmap`` a batch rule computes the same
    distances and counts faster (see the comment above ``_SUB_BLOCK``), in sub-blocks of
    ``sub_block`` grids (a tuning knob only: every value gives the same bits).
    """
    return _relaxer(float(cell), int(sub_block))(cost, jnp.asarray(target_ij, jnp.int32))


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


@functools.partial(jax.jit, static_argnames=("grid", "p", "temperature", "floor"))
def shortest_path_predict(
    weights,
    passable,
    start_xy,
    target_xy,
    grid: GridConfig,
    p: int,
    scale=1.0,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
) -> PathResult:
    """Predicted trajectory for one agent: cheapest path from start to target, walked in p steps.

    weights [H, W] (may hold -inf obstacles and +inf at the destination), passable [H, W] bool,
    start_xy [2], target_xy [2] agent frame (cells via ``grid.cell_of``, clipped into the grid),
    scale [] array. Returns ``PathResult(traj [p, 2], reached [], iterations [])``. When not
    reached (unreachable target or impassable start cell) ``traj`` is the straight line from
    ``start_xy`` to ``target_xy`` walked in ``p`` uniform steps.
    """
    cost, cells, length, reached, iters = solve_path(
        weights, passable, start_xy, target_xy, grid, scale, temperature=temperature, floor=floor
    )
    traj = walk_path(cells, length, start_xy, target_xy, grid, p)
    return PathResult(traj, reached, iters)


def solve_path(weights, passable, start_xy, target_xy, grid: GridConfig, scale=1.0, *,
               temperature: float = DEFAULT_TEMPERATURE, floor: float = DEFAULT_FLOOR):
    """Cost map, converged distances and the extracted cell path of one agent.

    Returns (cost [H, W], cells [H*W, 2], length [], reached [], iterations []); the
    start and target cells are ``grid.cell_of`` of the points, clipped into the grid.
    """
    cost = cell_cost(weights, passable, scale, temperature=temperature, floor=floor)
    si, sj, _ = grid.cell_of(jnp.asarray(start_xy))
    ti, tj, _ = grid.cell_of(jnp.asarray(target_xy))
    start_ij, target_ij = jnp.stack([si, sj]), jnp.stack([ti, tj])
    dist, iters = distance_to_target(cost, target_ij, cell=grid.cell)
    cells, length, reached = extract_path(dist, cost, start_ij, target_ij, cell=grid.cell)
    return cost, cells, length, reached, iters


@functools.partial(jax.jit, static_argnames=("grid", "p", "temperature", "floor"))
def batched_shortest_path(
    weights,
    passable,
    start_xy,
    target_xy,
    grid: GridConfig,
    p: int,
    scale=1.0,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
) -> PathResult:
    """``shortest_path_predict`` over a batch.

    weights [B, H, W], passable [B, H, W], start_xy [B, 2], target_xy [B, 2], scale [] shared.
    Returns ``PathResult(traj [B, p, 2], reached [B], iterations [B])``.
    """
    def one(w, ok, s, t, sc):
        return shortest_path_predict(
            w, ok, s, t, grid, p, sc, temperature=temperature, floor=floor
        )

    return jax.vmap(one, in_axes=(0, 0, 0, 0, None))(weights, passable, start_xy, target_xy, scale)


def distances(cost, target_ij, *, cell: float = 0.2, method: str = "jacobi"):
    """Cost-to-go to ``target_ij``, by the chosen relaxation. -> (dist [H, W], count [] int32).

    ``method="jacobi"``: ``distance_to_target`` (Bellman-Ford sweeps; count = sweeps).
    ``method="sweeping"``: ``pfmap_jax.sweeping.sweeping_distance_to_target`` (Gauss-Seidel
    fast sweeping; count = rounds of a downward + upward pass). Both converge to the same
    shortest distances (up to float rounding of path sums, relative ~1e-7) and both are
    jittable and vmappable.
    """
    if method == "jacobi":
        return distance_to_target(cost, target_ij, cell=cell)
    if method == "sweeping":
        from pfmap_jax.sweeping import sweeping_distance_to_target

        return sweeping_distance_to_target(cost, target_ij, cell=cell)
    raise ValueError(f"unknown method {method!r} (expected 'jacobi' or 'sweeping')")


# Sub-block size for concurrent calls: measured best at 64 when two calls share the two
# cores (one call alone: 128, ``_SUB_BLOCK``); see results/bench.md.
_THREADED_SUB_BLOCK = 64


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
        sub_block = _THREADED_SUB_BLOCK if workers > 1 else _SUB_BLOCK
    fn = _batched_distances(float(cell), int(sub_block))
    return map_chunks(lambda a: fn(*a), (np.asarray(cost, np.float32), np.asarray(target_ij, np.int32)), chunk, workers)
