"""Grid kernels of the batched map stage (``maps.batch``): one call for a batch ``[B, ...]``,
each with the same bits as the per-agent kernel of ``maps.feature_map`` vmapped.

Why they are faster (XLA:CPU, batch 4096; measured):

* phi_v / phi_dmin: the old kernel broadcast the cell centres against every neighbour,
  ``[B, H, W, K, 2]``, and took a square root per (cell, neighbour). The squared offsets are
  separable (``dx^2`` depends on the row, ``dy^2`` on the column), so only ``[K, H]`` and
  ``[K, W]`` are computed, and ``sqrt(sq) <= r`` becomes ``sq <= T(r)`` with ``T(r)`` the
  largest float32 whose square root rounds to at most ``r`` (``sqrt_threshold``, exact):
  one add and one compare per (neighbour, cell).
* obstacles: every (cell, slot) pair of all 16 + 8 segment and circle slots was evaluated,
  real or padding; here a loop runs over the slots up to the last real one in the batch
  (zero trips in a scene without obstacles), with the old per-cell expression.
* the scatter-adds of phi_in / phi_c: a vmapped 2-D scatter is a serial loop with a batch
  index per update on XLA:CPU; one flat 1-D scatter into ``[B * H * W]`` applies the same
  updates in the same order (the same bits), about 4x faster.
* Imp: the two sums over a trailing axis of 2 (separate YNN reductions) become two adds
  of materialised products in one elementwise kernel.

Why the bits are the same: every value comes from the same float32 operations in the same
order. Two rules of XLA:CPU matter. (1) A loop fusion contracts ``a * b + c`` into one FMA
(one rounding), while the old ``jnp.sum(x * x, -1)`` over an axis of 2 adds separately
rounded products; where the old code did that, the products here are materialised by a
product reduction with 1 (``_squares``, ``_materialise``: exact, and a fusion root, so no
consumer can contract them). (2) Sums over longer axes keep their old shapes and calls.

Dtypes: float32 everywhere a value is (the map's dtype, ``params.w0.dtype``; the bit
equality is with the float32 per-agent kernel), int32 for cell indices: a flat index
``b * H * W + cell`` needs ``B * H * W < 2**31`` (630 cells per map: 3.4 million queries per
call), bool for masks. ``sqrt_threshold`` works on the int32 bit pattern of float32.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.maps.influence import central_motion
from pfmap_jax.params import MapConfig

# ----------------------------------------------------------------------------- helpers


def sqrt_threshold(d):
    """``T(d)``: the largest float32 ``x >= 0`` with ``sqrt(x) <= d`` (IEEE sqrt). d [...] -> [...].

    ``sqrt`` is correctly rounded, hence monotone, so ``sqrt(x) <= d  <=>  x <= T(d)`` for
    every ``x >= 0``. ``T(d)`` lies within a few ulps of ``fl(d * d)``; the candidates
    ``fl(d*d) + k ulp``, k = -4..4, are tested and the largest that passes is kept (checked
    against NumPy on every 7th float32 in [1/8, 16) and 200k log-uniform values in
    [1e-30, 1e30], ``tests/maps/test_batch_maps.py``). d < 0 gives
    -1 and so does NaN (no x passes), as ``sqrt(x) <= d`` would. Denormals: XLA:CPU flushes
    them to zero on both sides of the comparison, and the equivalence holds there too
    (``tests/maps/test_batch_maps.py``).
    """
    d = jnp.asarray(d, jnp.float32)
    x0 = d * d
    bits = lax.bitcast_convert_type(x0, jnp.int32)
    best = jnp.full_like(d, -1.0)
    for k in range(-4, 5):  # ascending, so the last passing candidate is the largest
        xb = jnp.maximum(bits + k, 0)
        x = lax.bitcast_convert_type(xb, jnp.float32)
        ok = jnp.sqrt(x) <= d  # NaN candidates (past inf) never pass
        best = jnp.where(ok, x, best)
    return jnp.where(d >= 0, best, -1.0)


def _squares(x):
    """``x * x`` rounded on its own and materialised. x [...] -> [...].

    A consumer must read the rounded product from memory: computed inside the consumer's
    loop fusion, ``x * x + y`` may be contracted into one FMA (one rounding), unlike the
    old kernels' sum of squares over a trailing axis of 2 (separately rounded products).
    A product reduction over ``(x * x, 1)`` is its own kernel on XLA:CPU (a fusion root,
    not the slow YNN path of a sum), exact (``1 * x^2 * 1``), and cheap on these small
    ``[..., K, H]`` arrays. (``lax.optimization_barrier`` does not survive XLA:CPU's
    pipeline as a fusion boundary.)
    """
    return jnp.prod(jnp.stack([x * x, jnp.ones_like(x)], axis=-1), axis=-1)


def prefix_count(x):
    """Inclusive prefix sum of an int array along its last axis (log-step shifts; exact).

    XLA:CPU turns ``jnp.cumsum`` of ints into an O(L^2) reduce-window; this is 6 shifted
    adds for L = 64.
    """
    n = x.shape[-1]
    s = 1
    while s < n:
        x = x + jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(s, 0)])[..., :n]
        s *= 2
    return x


def _materialise(x):
    """``x`` itself as its own kernel (a product reduction with 1 over a new leading axis:
    exact), so that no consumer fuses, and FMA-contracts, its producers."""
    return jnp.prod(jnp.stack([x, jnp.ones_like(x)]), axis=0)


def _cell_index(grid: GridConfig, xy):
    """Flat cell index ``i * W + j`` of points (clipped, as ``grid.cell_of``) and inside. [...]"""
    i, j, inside = grid.cell_of(xy)
    return i * grid.cols + j, inside


def scatter_cells(grid: GridConfig, xy, vals):
    """Sum ``vals`` [B, N] into the cells of ``xy`` [B, N, 2] -> [B, H, W], points outside drop.

    The same updates, in the same order, as ``feature_map._scatter`` vmapped (one serial
    scatter-add per cell, point 0 first), so the same bits; one flat 1-D scatter instead of
    a batched 2-D one.
    """
    B, N = vals.shape
    hw = grid.rows * grid.cols
    flat, inside = _cell_index(grid, xy)  # [B, N]
    v = jnp.where(inside, vals, 0.0)
    idx = (jnp.arange(B, dtype=jnp.int32)[:, None] * hw + flat).reshape(-1)
    out = jnp.zeros(B * hw, vals.dtype).at[idx].add(v.reshape(-1), mode="promise_in_bounds")
    return out.reshape((B,) + grid.shape)


# ----------------------------------------------------------------------------- influence


def neighbour_imp(obs, nbr, nbr_mask, *, dt: float = 0.4, v_floor: float = 1e-3):
    """``maps.influence.neighbour_influence`` of one agent, the same bits: obs [f, 2], nbr [K, f, 2],
    nbr_mask [K, f] -> [K, f] (0 where masked).

    The old kernel summed ``rel * rel`` and ``rel * heading`` over a trailing axis of 2 in
    two YNN reductions (separately rounded products); here the two products are added in
    the elementwise kernel, each behind a select on the neighbour mask so that no FMA can
    form (masked entries are zeroed at the end anyway). (Not two exponentials instead of
    three: ``common * exp(where(...))`` is rewritten by XLA into ``exp(a + b)``, other bits.)
    """
    speed, heading = central_motion(obs, dt=dt)  # [f], [f, 2]
    rel = nbr - obs[None]  # [K, f, 2]
    m = nbr_mask
    p = _materialise(jnp.stack([rel * rel, rel * heading[None]]))  # [2, K, f, 2] rounded products
    sq = p[0, ..., 0] + p[0, ..., 1]
    d = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)  # [K, f]
    in_front = p[1, ..., 0] + p[1, ..., 1] > 0
    v = speed[None]
    d2 = d * d
    common = jnp.exp(-0.25 * v * d2)
    front = jnp.exp(-0.5 * d2 / jnp.maximum(v, v_floor))
    behind = jnp.exp(-v * d2)
    return jnp.where(m, common * jnp.where(in_front, front, behind), 0.0)


# ----------------------------------------------------------------------------- per-cell terms


def _axes(grid: GridConfig, dtype=np.float32):
    """Row centres x [H] and column centres y [W] as constants: the values of
    ``grid.centres()``, computed with the same float32 operations on the host.

    Constants on purpose: computed inside a fusion, ``(i + 0.5) * cell - p`` would be
    contracted into an FMA and round differently from the old map (which materialises
    ``centres`` once, then subtracts).
    """
    dt = np.dtype(dtype)
    cell, x0, y0 = dt.type(grid.cell), dt.type(grid.x_min), dt.type(grid.y_min)
    xs = (np.arange(grid.rows).astype(dt) + dt.type(0.5)) * cell
    ys = (np.arange(grid.cols).astype(dt) + dt.type(0.5)) * cell
    if grid.x_min != 0.0:  # XLA drops an add of 0.0
        xs = xs + x0
    if grid.y_min != 0.0:
        ys = ys + y0
    return jnp.asarray(xs), jnp.asarray(ys)


def within_cells(grid: GridConfig, pts, thr, dtype=np.float32):
    """Cells whose centre lies within some point's radius: ``any_k dist(centre, pts[k]) <=
    r_k``, with ``thr = sqrt_threshold(r)`` [K] (-1 drops a point). pts [K, 2] -> [H, W].

    ``dist = _norm(centre - p)`` as the old kernels take it (``sqrt`` of separately rounded
    squares summed) and ``sqrt(sq) <= r  <=>  sq <= T(r)``, so each (point, cell) costs one
    add and one compare: the squared offsets are separable, ``dx^2[k, i] + dy^2[k, j]``.
    """
    xs, ys = _axes(grid, dtype)
    dx2 = _squares(xs[None, :] - pts[:, 0:1])  # [K, H]
    dy2 = _squares(ys[None, :] - pts[:, 1:2])  # [K, W]
    near = jnp.zeros(grid.shape, bool)
    for k in range(pts.shape[0]):  # unrolled: one fused elementwise pass, no reduction kernel
        near = near | (dx2[k][:, None] + dy2[k][None, :] <= thr[k])
    return near


def speed_cells(grid: GridConfig, start, radius, dtype=np.float32):
    """phi_v cells (``_norm(centres - start) <= radius``): start [2], radius [] -> [H, W]."""
    return within_cells(grid, start[None], sqrt_threshold(radius)[None], dtype)


def near_neighbour_cells(grid: GridConfig, pos, seen, d, dtype=np.float32):
    """phi_dmin cells (``any(_norm(centres[:, :, None] - pos) <= d & seen)``): pos [K, 2],
    seen [K], d [] -> [H, W] bool."""
    return within_cells(grid, pos, jnp.where(seen, sqrt_threshold(d), -1.0), dtype)


def _segment_hit(cfg: MapConfig, s, c, dtype):
    """Cells hit by one segment s [4] (the old per-(cell, segment) expression). -> [H, W]."""
    g = cfg.grid
    cx, cy = c[..., 0], c[..., 1]
    ax, ay, bx, by = s[0], s[1], s[2], s[3]
    m = cfg.obstacle_margin
    if cfg.obstacle_rule == "touch":
        h = 0.5 * g.cell + m + 1e-5
        over_x = (jnp.minimum(ax, bx) <= cx + h) & (jnp.maximum(ax, bx) >= cx - h)
        over_y = (jnp.minimum(ay, by) <= cy + h) & (jnp.maximum(ay, by) >= cy - h)
        nx, ny = -(by - ay), bx - ax
        over_n = jnp.abs(nx * (cx - ax) + ny * (cy - ay)) <= h * (jnp.abs(nx) + jnp.abs(ny))
        return over_x & over_y & over_n
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    t = jnp.clip(((cx - ax) * dx + (cy - ay) * dy) / jnp.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    ex, ey = cx - (ax + t * dx), cy - (ay + t * dy)
    return ex * ex + ey * ey <= (0.5 * g.cell + m) ** 2


def _circle_hit(cfg: MapConfig, o, c, dtype):
    """Cells hit by one circle o [3] (x, y, r). -> [H, W]."""
    g = cfg.grid
    cx, cy = c[..., 0], c[..., 1]
    px, py, r = o[0], o[1], o[2]
    m = cfg.obstacle_margin
    if cfg.obstacle_rule == "touch":
        h = 0.5 * g.cell + m + 1e-5
        qx = jnp.clip(px, cx - h, cx + h)
        qy = jnp.clip(py, cy - h, cy + h)
        return (qx - px) ** 2 + (qy - py) ** 2 <= r**2
    return (cx - px) ** 2 + (cy - py) ** 2 <= (r + m) ** 2


def blocked_cells(cfg: MapConfig, seg, seg_mask, circ, circ_mask, dtype=jnp.float32):
    """``obstacle_cells`` for a batch: seg [B, S, 4], seg_mask [B, S], circ [B, C, 3],
    circ_mask [B, C] -> [B, H, W] bool.

    A loop over the slots up to the last real one anywhere in the batch (none: no trips);
    each trip evaluates one slot for the whole batch with the old per-cell expression.
    """
    g = cfg.grid
    B = seg.shape[0]
    c = g.centres()  # [H, W, 2] as the old kernel builds it

    def count(mask):  # slots up to the last real one in the batch
        n = mask.shape[1]
        last = jnp.max(jnp.where(mask, jnp.arange(1, n + 1, dtype=jnp.int32)[None, :], 0))
        return last

    def run(hit_fn, objs, mask, acc):
        def body(k, a):
            o = lax.dynamic_index_in_dim(objs, k, axis=1, keepdims=False)  # [B, n]
            mk = lax.dynamic_index_in_dim(mask, k, axis=1, keepdims=False)  # [B]
            hit = jax.vmap(lambda oo: hit_fn(cfg, oo, c, dtype))(o)  # [B, H, W]
            return a | (hit & mk[:, None, None])
        return lax.fori_loop(0, count(mask), body, acc)

    acc = jnp.zeros((B,) + g.shape, bool)
    acc = run(_segment_hit, seg, seg_mask, acc)
    return run(_circle_hit, circ, circ_mask, acc)
