"""The probabilistic feature map of section 3.2 (eq. 13) for a batch of query structures.

    w_ij = w0 + phi_in + phi_o + phi_c + phi_d + phi_l + phi_v + phi_dmin

``build_map`` takes every input with a leading [B] (agent frames: origin at the last observed
position, x along the heading) and returns a ``FeatureMap`` [B, ...]; one query is a batch of
one (``maps.query.query_map``). Each term is switched by ``cfg.terms``.

The two infinite terms are not stored as infinities, so that nothing downstream ever
meets ``inf - inf`` or ``0 * inf`` (NaN):

* ``phi_o = -inf`` in obstacle cells  ->  ``passable[i, j] = False``. A weight of -inf
  makes a cell's step cost infinite; the path stage instead never enters a cell that is
  not passable, which is the same set of paths.
* ``phi_d = +inf`` at the destination cell  ->  ``target_ij``. A weight of +inf makes
  entering the destination cell free and makes it the best cell of the map; the path
  stage instead ends its path at ``target_ij`` (and at the exact destination point),
  which is what the +inf is there to force.

``weights`` is therefore finite and equals ``w0 + sum(terms)`` exactly (the finite terms);
``with_infinities`` rebuilds the literal eq. 13 map for plots or checks.

Cell rules (readings; see ``MapConfig`` for the options):

* phi_in: ``-scale * decay^(f-t) * Imp(m, n, t)`` added to the cell holding neighbour
  n at observed step t (t = 1..f, so the current step has weight 1); steps outside the
  grid or masked add nothing. Contributions of several neighbours/steps add up.
* phi_o: segments and circles: every cell whose square (grown by ``cfg.obstacle_margin``)
  the obstacle meets, so that no diagonal step slips through a wall.
* phi_c: ``cand_w[c] * (number of future steps of candidate c in the cell)``, for the
  first ``cfg.n_candidates`` candidates marked real.
* phi_l: +mu on cells with ``Linearity(i, j) <= l`` against the line from the start
  (``obs[-1]``) to ``dest``: the distance of the cell's nearest point from the line over the
  line's length, in percent, on cells overlapping the segment (none when ``dest`` is the
  start or ``l < 0``).
* phi_v: +nu on cells whose centre is within ``v * p`` (metres; v in m/step) of the start
  (METHOD reading: a radius, not the squared distance the formula literally writes).
* phi_dmin: eta (once, not per neighbour) on cells whose centre is within ``d`` of some
  neighbour's last seen position (figure 5f), only when ``d > 0``.

Layout (XLA:CPU, batch 4096: about 3x the time of the per-agent kernels vmapped):

* phi_v / phi_dmin: the squared offsets of the cell centres are separable (``dx^2`` depends
  on the row, ``dy^2`` on the column), so only ``[K, H]`` and ``[K, W]`` are computed, and
  ``sqrt(sq) <= r`` becomes ``sq <= T(r)`` with ``T(r)`` the largest float32 whose square root
  rounds to at most ``r`` (``sqrt_threshold``, exact): one add and one compare per
  (neighbour, cell).
* obstacles: a loop over the slots up to the last real one in the batch (zero trips in a
  scene without obstacles).
* the scatter-adds of phi_in / phi_c: one flat 1-D scatter into ``[B * H * W]`` (a vmapped
  2-D scatter is a serial loop with a batch index per update on XLA:CPU).
* sums of squares over a trailing axis of 2 are two adds of separately rounded products,
  materialised (``_squares``, ``grid.materialise``) where a loop fusion would otherwise contract
  ``a * b + c`` into one FMA: the values do not depend on how XLA fuses the consumers.

Dtypes: float32 values (``params.w0.dtype``), int32 cell indices (a flat index
``b * H * W + cell`` needs ``B * H * W < 2**31``: 3.4 million queries per call), bool masks.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.grid import GridConfig, materialise
from pfmap_jax.maps.influence import neighbour_influence
from pfmap_jax.maps.region import last_seen
from pfmap_jax.params import MapConfig, MapParams


class MapTerms(NamedTuple):
    """The finite additive terms of eq. 13, each [B, H, W] (zeros when switched off)."""

    neighbours: jax.Array  # [B, H, W]  phi_in (<= 0)
    candidates: jax.Array  # [B, H, W]  phi_c (>= 0)
    linearity: jax.Array  # [B, H, W]  phi_l (0 or mu)
    speed: jax.Array  # [B, H, W]  phi_v (0 or nu)
    min_distance: jax.Array  # [B, H, W]  phi_dmin (0 or eta)


class FeatureMap(NamedTuple):
    """The maps of a batch (shapes without the leading [B] for one query)."""

    weights: jax.Array  # [B, H, W]  finite: w0 + sum(terms)
    passable: jax.Array  # [B, H, W] bool  False where phi_o = -inf (all True when off)
    target_ij: jax.Array  # [B, 2] int32  cell of the destination (phi_d = +inf), clipped into the grid
    target_inside: jax.Array  # [B] bool  destination inside the rectangle (else target_ij is clipped)
    has_target: jax.Array  # [B] bool  the destination term is on
    terms: MapTerms  # each [B, H, W]


def with_infinities(fm: FeatureMap):
    """The literal eq. 13 map: -inf on impassable cells, +inf on the target cell. [.., H, W].

    For plots and checks only: the target wins over an obstacle in the same cell.
    """
    w = jnp.where(fm.passable, fm.weights, -jnp.inf)
    i, j = fm.target_ij[..., 0], fm.target_ij[..., 1]
    H, W = fm.weights.shape[-2:]
    hit = (jnp.arange(H)[:, None] == i[..., None, None]) & (jnp.arange(W)[None, :] == j[..., None, None])
    return jnp.where(hit & fm.has_target[..., None, None], jnp.inf, w)


# ----------------------------------------------------------------------------- exact helpers


def sqrt_threshold(d):
    """``T(d)``: the largest float32 ``x >= 0`` with ``sqrt(x) <= d`` (IEEE sqrt). d [...] -> [...].

    ``sqrt`` is correctly rounded, hence monotone, so ``sqrt(x) <= d  <=>  x <= T(d)`` for
    every ``x >= 0``. ``T(d)`` lies within a few ulps of ``fl(d * d)``; the candidates
    ``fl(d*d) + k ulp``, k = -4..4, are tested and the largest that passes is kept (checked
    against NumPy, ``tests/maps/test_feature_map.py``). d < 0 gives -1 and so does NaN (no x
    passes), as ``sqrt(x) <= d`` would. Denormals: XLA:CPU flushes them to zero on both sides
    of the comparison, and the equivalence holds there too.
    """
    d = jnp.asarray(d, jnp.float32)
    bits = lax.bitcast_convert_type(d * d, jnp.int32)
    best = jnp.full_like(d, -1.0)
    for k in range(-4, 5):  # ascending, so the last passing candidate is the largest
        x = lax.bitcast_convert_type(jnp.maximum(bits + k, 0), jnp.float32)
        best = jnp.where(jnp.sqrt(x) <= d, x, best)  # NaN candidates (past inf) never pass
    return jnp.where(d >= 0, best, -1.0)


def _squares(x):
    """``x * x`` rounded on its own and materialised. x [...] -> [...]."""
    return materialise(x * x)


def _norm(x):
    """|x| over the last axis of 2 (0 at 0, with a finite gradient there). The two squares are
    added explicitly: XLA:CPU hands a reduction over a trailing axis of 2 to a library kernel
    (4 ns per element), against a loop fusion for the plain sum."""
    sq = x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1]
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def scatter_cells(grid: GridConfig, xy, vals):
    """Sum ``vals`` [B, N] into the cells of ``xy`` [B, N, 2] -> [B, H, W], points outside drop.

    One flat 1-D scatter-add, point 0 first, in the cells of ``grid.cell_of``.
    """
    B, N = vals.shape
    hw = grid.rows * grid.cols
    i, j, inside = grid.cell_of(xy)  # [B, N]
    v = jnp.where(inside, vals, 0.0)
    idx = (jnp.arange(B, dtype=jnp.int32)[:, None] * hw + i * grid.cols + j).reshape(-1)
    out = jnp.zeros(B * hw, vals.dtype).at[idx].add(v.reshape(-1), mode="promise_in_bounds")
    return out.reshape((B,) + grid.shape)


# ----------------------------------------------------------------------------- per-cell terms


def _axes(grid: GridConfig, dtype=np.float32):
    """Row centres x [H] and column centres y [W] as constants: the values of
    ``grid.centres()``, computed with the same float32 operations on the host (a constant
    cannot be FMA-contracted into its consumers)."""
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
    """Cells whose centre lies within some point's radius: ``any_k |centre - pts[k]| <= r_k``,
    with ``thr = sqrt_threshold(r)`` [K] (-1 drops a point). pts [K, 2] -> [H, W] bool.

    The distance is the square root of the two separately rounded squares summed, and
    ``sqrt(sq) <= r  <=>  sq <= T(r)``: each (point, cell) costs one add and one compare.
    """
    xs, ys = _axes(grid, dtype)
    dx2 = _squares(xs[None, :] - pts[:, 0:1])  # [K, H]
    dy2 = _squares(ys[None, :] - pts[:, 1:2])  # [K, W]
    near = jnp.zeros(grid.shape, bool)
    for k in range(pts.shape[0]):  # unrolled: one fused elementwise pass, no reduction kernel
        near = near | (dx2[k][:, None] + dy2[k][None, :] <= thr[k])
    return near


def linearity_cells(cfg: MapConfig, start, dest, l):
    """Cells [H, W] bool with Linearity(i, j) <= l against the segment start [2] -> dest [2]."""
    g = cfg.grid
    rel = g.centres() - start  # [H, W, 2]
    line = dest - start
    length = _norm(line)
    ok = length > 1e-6
    u = line / jnp.where(ok, length, 1.0)
    along = rel[..., 0] * u[0] + rel[..., 1] * u[1]  # [H, W]
    dev = jnp.abs(rel[..., 1] * u[0] - rel[..., 0] * u[1])  # [H, W]
    ext = 0.5 * g.cell * (jnp.abs(u[0]) + jnp.abs(u[1]))  # half-width of a cell on either axis
    dev_cell = jnp.maximum(dev - ext, 0.0)  # nearest point of the cell to the line
    overlaps = (along + ext >= 0.0) & (along - ext <= length)
    lin = dev_cell / jnp.where(ok, length, 1.0) * 100.0
    return ok & overlaps & (lin <= l)


def _segment_hit(cfg: MapConfig, s, c):
    """Cells [H, W] hit by one segment s [4] (x1, y1, x2, y2); c [H, W, 2] cell centres."""
    g = cfg.grid
    cx, cy = c[..., 0], c[..., 1]
    ax, ay, bx, by = s[0], s[1], s[2], s[3]
    # Obstacles lying exactly on a cell border block both sides: 10 um of slack keeps
    # float32 rounding from dropping them from both.
    h = 0.5 * g.cell + cfg.obstacle_margin + 1e-5
    # Separating axes of a segment and a square: x, y and the segment's normal.
    over_x = (jnp.minimum(ax, bx) <= cx + h) & (jnp.maximum(ax, bx) >= cx - h)
    over_y = (jnp.minimum(ay, by) <= cy + h) & (jnp.maximum(ay, by) >= cy - h)
    nx, ny = -(by - ay), bx - ax
    over_n = jnp.abs(nx * (cx - ax) + ny * (cy - ay)) <= h * (jnp.abs(nx) + jnp.abs(ny))
    return over_x & over_y & over_n


def _circle_hit(cfg: MapConfig, o, c):
    """Cells [H, W] hit by one circle o [3] (x, y, r); c [H, W, 2] cell centres."""
    g = cfg.grid
    cx, cy = c[..., 0], c[..., 1]
    px, py, r = o[0], o[1], o[2]
    h = 0.5 * g.cell + cfg.obstacle_margin + 1e-5
    qx = jnp.clip(px, cx - h, cx + h)  # nearest point of the square to the circle centre
    qy = jnp.clip(py, cy - h, cy + h)
    return (qx - px) ** 2 + (qy - py) ** 2 <= r**2


def blocked_cells(cfg: MapConfig, seg, seg_mask, circ, circ_mask):
    """Blocked cells [B, H, W] bool. seg [B, S, 4], seg_mask [B, S], circ [B, C, 3], circ_mask [B, C].

    A loop over the slots up to the last real one anywhere in the batch (none: no trips);
    each trip evaluates one slot for the whole batch.
    """
    c = cfg.grid.centres()  # [H, W, 2]

    def run(hit_fn, objs, mask, acc):
        n = mask.shape[1]
        count = jnp.max(jnp.where(mask, jnp.arange(1, n + 1, dtype=jnp.int32)[None, :], 0))

        def body(k, a):
            o = lax.dynamic_index_in_dim(objs, k, axis=1, keepdims=False)  # [B, 4] or [B, 3]
            mk = lax.dynamic_index_in_dim(mask, k, axis=1, keepdims=False)  # [B]
            hit = jax.vmap(lambda oo: hit_fn(cfg, oo, c))(o)  # [B, H, W]
            return a | (hit & mk[:, None, None])
        return lax.fori_loop(0, count, body, acc)

    acc = jnp.zeros((seg.shape[0],) + cfg.grid.shape, bool)
    return run(_circle_hit, circ, circ_mask, run(_segment_hit, seg, seg_mask, acc))


# ----------------------------------------------------------------------------- the map


def build_map(params: MapParams, cfg: MapConfig, obs, nbr, nbr_mask, person, seg, seg_mask, circ,
              circ_mask, cand, cand_mask, dest, scale=None) -> FeatureMap:
    """Feature maps of a batch (eq. 13). Jittable with ``cfg`` static.

    Args:
      obs [B, f, 2], nbr [B, K, f, 2], nbr_mask [B, K, f], person (l, v, d) each [B],
      seg [B, S, 4], seg_mask [B, S], circ [B, C, 3], circ_mask [B, C], cand [B, k, p, 2],
      cand_mask [B, k], dest [B, 2] (e.g. ``predict_destination``), all in agent frames.
      scale [B] (optional, >= 1): metres per cell are ``scale`` times the configured size
        (``pfmap_plus``): every length the map reads is divided by ``scale`` (positions,
        candidates, destination, obstacles, ``v`` and ``d``), except that ``Imp`` (eqs. 1-2,
        non-linear in lengths) is taken in metres and only the cells it lands in are scaled.
    Returns:
      ``FeatureMap`` [B, ...] (on the scaled grid with ``scale``).
    """
    g = cfg.grid
    dtype = params.w0.dtype
    B, f = obs.shape[:2]
    obs = jnp.asarray(obs, dtype)
    nbr, nbr_mask = jnp.asarray(nbr, dtype), jnp.asarray(nbr_mask, bool)
    cand, cand_mask = jnp.asarray(cand, dtype), jnp.asarray(cand_mask, bool)
    seg, circ, dest = jnp.asarray(seg, dtype), jnp.asarray(circ, dtype), jnp.asarray(dest, dtype)
    l, v, d = (jnp.asarray(x, dtype) for x in person)
    obs_m, nbr_m = obs, nbr  # metres, for Imp
    if scale is not None:
        inv = 1.0 / scale  # [B]
        i2, i3, i4 = inv[:, None], inv[:, None, None], inv[:, None, None, None]
        obs, nbr, seg, circ, cand, dest = obs * i3, nbr * i4, seg * i3, circ * i3, cand * i4, dest * i2
        v, d = v * inv, d * inv
    start = obs[:, -1]  # [B, 2]
    zeros = jnp.zeros((B,) + g.shape, dtype)

    if cfg.on("neighbours"):
        K = nbr.shape[1]
        imp = jax.vmap(lambda o, n, m: neighbour_influence(o, n, m, dt=cfg.dt))(obs_m, nbr_m, nbr_mask)
        decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=dtype)  # [f]  0.1^(f-t)
        vals = jnp.where(nbr_mask, -params.nbr_scale * decay[None] * imp, 0.0)  # [B, K, f]
        phi_in = scatter_cells(g, nbr.reshape(B, K * f, 2), vals.reshape(B, K * f))
    else:
        phi_in = zeros
    if cfg.on("candidates"):
        n, p = min(cand.shape[1], cfg.n_candidates), cand.shape[2]
        w = params.cand_w[:n][None] * jnp.asarray(cand_mask[:, :n], params.cand_w.dtype)  # [B, n]
        vals = jnp.broadcast_to(w[:, :, None], (B, n, p))
        phi_c = scatter_cells(g, cand[:, :n].reshape(B, n * p, 2), vals.reshape(B, n * p))
    else:
        phi_c = zeros
    if cfg.on("linearity"):
        phi_l = jnp.where(jax.vmap(lambda s, de, ll: linearity_cells(cfg, s, de, ll))(start, dest, l), params.mu, 0.0)
    else:
        phi_l = zeros
    if cfg.on("speed"):
        near = jax.vmap(lambda s, r: within_cells(g, s[None], sqrt_threshold(r)[None], dtype))(start, v * cfg.horizon)
        phi_v = jnp.where(near, params.nu, 0.0)
    else:
        phi_v = zeros
    if cfg.on("min_distance"):
        def one(nb, nm, di):
            pos, seen = last_seen(nb, nm)
            return within_cells(g, pos, jnp.where(seen, sqrt_threshold(di), -1.0), dtype)
        near = jax.vmap(one)(nbr, nbr_mask, d)
        phi_dm = jnp.where(near & (d > 0)[:, None, None], params.eta, 0.0)
    else:
        phi_dm = zeros

    terms = MapTerms(phi_in, phi_c, phi_l.astype(dtype), phi_v.astype(dtype), phi_dm.astype(dtype))
    weights = params.w0 + sum(terms)
    if cfg.on("obstacles"):
        passable = ~blocked_cells(cfg, seg, jnp.asarray(seg_mask, bool), circ, jnp.asarray(circ_mask, bool))
    else:
        passable = jnp.ones((B,) + g.shape, bool)
    ti, tj, inside = g.cell_of(dest)
    return FeatureMap(
        weights=weights,
        passable=passable,
        target_ij=jnp.stack([ti, tj], axis=-1).astype(jnp.int32),
        target_inside=inside,
        has_target=jnp.broadcast_to(jnp.asarray(cfg.on("destination")), (B,)),
        terms=terms,
    )
