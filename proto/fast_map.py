"""Faster eq. 13 feature maps for a batch, with the same bits as ``model.query_map`` vmapped.

Prototype for the map stage of issue 14 (item 4). ``fast_query_maps`` replaces
``jax.vmap(query_map)`` (personality, eq. 14 destination, eq. 13 map) inside the jitted
predictor; ``fast_build_maps`` replaces ``feature_map.build_maps``. Self-contained: it
imports the package's types and unchanged helpers only.

Where the time went in the old kernel (XLA:CPU, batch 4096, see proto/bench_stages.py):

* phi_dmin broadcast centres against every neighbour, ``[B, H, W, K, 2]``, and summed the
  trailing axis of 2 in a separate (YNN) reduction kernel: a 124 MB intermediate, then a
  square root per (cell, neighbour). Here the squared offsets are separable
  (``dx^2`` depends on the row, ``dy^2`` on the column), so only ``[B, K, H]`` and
  ``[B, K, W]`` are computed, and ``sqrt(sq) <= d`` becomes ``sq <= T(d)`` with ``T(d)``
  the largest float whose square root rounds to at most ``d`` (exact, see
  ``sqrt_threshold``): one add and one compare per (neighbour, cell), no square root.
* obstacle_cells evaluated every (cell, segment) and (cell, circle) pair for all 16 + 8
  slots, real or padding; most scenes have none. Here a loop runs over the slots up to the
  last real one in the batch (zero trips without obstacles), with the old per-cell
  expression unchanged.
* the two scatter-adds were vmapped into a batched 2-D scatter, which XLA:CPU runs as a
  slow serial loop with a batch index per update; one flat 1-D scatter into ``[B * H * W]``
  applies the same updates in the same order (the same bits) about 4x faster.
* personality argsorted the 64-step history mask (a sort per query) to close gaps; the
  stable order of a boolean mask is a closed form (cumulative counts), inverted here with a
  one-hot ``[L, L]`` compare. Only the features the map uses are computed.

Why the bits are the same: every value is produced by the same float operations in the same
order. Two rules of XLA:CPU matter. (1) A loop fusion contracts ``a * b + c`` into one FMA
(one rounding), while a sum over a trailing axis of 2 (``jnp.sum(x * x, -1)``) runs as a
separate YNN reduction of separately rounded products; where the old code summed squares
that way, the products here sit behind ``lax.optimization_barrier`` so that no FMA forms.
(2) Sums over longer axes (the personality means, eq. 14) keep their old shapes and calls,
so they reduce in the same order. ``proto/test_fast_map.py`` checks every output with
``np.array_equal`` on every test query of the five scenes (pfmap and pfmap_plus).
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.destination import predict_destination
from pfmap_jax.feature_map import FeatureMap, MapTerms, _last_seen, linearity_cells
from pfmap_jax.grid import GridConfig
from pfmap_jax.influence import central_motion
from pfmap_jax.params import MapConfig, MapParams

# ----------------------------------------------------------------------------- helpers


def sqrt_threshold(d):
    """``T(d)``: the largest float32 ``x >= 0`` with ``sqrt(x) <= d`` (IEEE sqrt). d [...] -> [...].

    ``sqrt`` is correctly rounded, hence monotone, so ``sqrt(x) <= d  <=>  x <= T(d)`` for
    every ``x >= 0``. ``T(d)`` lies within a few ulps of ``fl(d * d)``; the candidates
    ``fl(d*d) + k ulp``, k = -4..4, are tested and the largest that passes is kept (checked
    exhaustively against NumPy over [0, 1e4] m in ``proto/test_fast_map.py``). d < 0 gives
    -1 and so does NaN (no x passes), as ``sqrt(x) <= d`` would. Denormals: XLA:CPU flushes
    them to zero on both sides of the comparison, and the equivalence holds there too
    (``proto/test_fast_map.py``).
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


def influence(obs, nbr, nbr_mask, *, dt: float = 0.4, v_floor: float = 1e-3):
    """``influence.neighbour_influence`` of one agent, the same bits: obs [f, 2], nbr [K, f, 2],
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


# ----------------------------------------------------------------------------- personality


def pack_history(hist, hist_mask):
    """Valid history points packed at the end in order, as ``personality`` does with
    ``hist[argsort(mask, stable=True)]``. hist [B, L, 2], hist_mask [B, L] -> (pts [B, L, 2],
    msk [B, L]); the packed mask is ``slot >= L - n_valid``.

    The stable order of a boolean mask is a closed form: a valid index's slot is
    ``L - n_valid + (valid before it)``, an invalid one's ``(invalid before it)``. The points
    are copied to their slots by one flat scatter (a permutation: the same values).
    """
    B, L = hist_mask.shape
    m = hist_mask.astype(jnp.int32)
    cv, ci = prefix_count(m), prefix_count(1 - m)
    n_valid = cv[:, -1:]
    slot = jnp.where(hist_mask, (L - n_valid) + cv - 1, ci - 1)  # [B, L]
    idx = (jnp.arange(B, dtype=jnp.int32)[:, None] * L + slot).reshape(-1)
    pts = jnp.zeros((B * L, 2), hist.dtype).at[idx].set(hist.reshape(-1, 2), mode="promise_in_bounds",
                                                       unique_indices=True)
    return pts.reshape(B, L, 2), jnp.arange(L)[None, :] >= (L - n_valid)


def segment_linearity_tail(pts, mask, *, still_eps: float = 1e-4):
    """``personality.segment_linearity`` for a mask whose valid points are a contiguous tail
    (every segment of a packed history): pts [n, 2], mask [n] -> [].

    Then ``first = n - count`` (0 when empty), ``last = n - 1`` and ``in_seg = mask``, closed
    forms of the old argmax/range tests; the arithmetic after them is the old one.
    """
    n = pts.shape[0]
    count = jnp.sum(mask.astype(jnp.int32))
    first = jnp.where(count > 0, n - count, 0)
    a, b = pts[first], pts[n - 1]
    chord = b - a
    dx = _safe_norm(chord)
    long_enough = dx > still_eps
    u = chord / jnp.where(long_enough, dx, 1.0)
    rel = pts - a  # [n, 2]
    lateral = jnp.abs(u[0] * rel[:, 1] - u[1] * rel[:, 0])  # [n]
    lin = jnp.max(jnp.where(mask, lateral, 0.0)) / jnp.where(long_enough, dx, 1.0) * 100.0
    moved = jnp.max(jnp.where(mask, _safe_norm(rel), 0.0)) > still_eps
    return jnp.where(long_enough, lin, jnp.where(moved, 0.0, -1.0))


def personality_l(pts, msk, *, f: int = 8, min_points: int = 3, still_eps: float = 1e-4):
    """``personality(...).l`` of one agent from its packed history (``pack_history``):
    pts [L, 2], msk [L] -> []."""
    L = pts.shape[0]
    n_seg = -(-L // f)
    pad = n_seg * f - L
    pts = jnp.concatenate([jnp.zeros((pad, 2), pts.dtype), pts], axis=0).reshape(n_seg, f, 2)
    msk = jnp.concatenate([jnp.zeros((pad,), bool), msk], axis=0).reshape(n_seg, f)
    lin = jax.vmap(lambda p, m: segment_linearity_tail(p, m, still_eps=still_eps))(pts, msk)  # [n_seg]
    counted = jnp.sum(msk, axis=1) >= min(min_points, f)
    n_counted = jnp.sum(counted)
    l = jnp.where(n_counted > 0, jnp.sum(jnp.where(counted, lin, 0.0)) / jnp.maximum(n_counted, 1), 0.0)
    return l.astype(pts.dtype)


def _safe_norm(x):
    sq = jnp.sum(x * x, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def personality_v(hist, hist_mask):
    """``personality(...).v``: mean step length over consecutive valid pairs. -> []."""
    steps = _safe_norm(hist[1:] - hist[:-1])
    pair = hist_mask[1:] & hist_mask[:-1]
    n_pair = jnp.sum(pair)
    v = jnp.where(n_pair > 0, jnp.sum(jnp.where(pair, steps, 0.0)) / jnp.maximum(n_pair, 1), 0.0)
    return v.astype(hist.dtype)


def personality_d(hist_mask, hist_nn, dtype, d_alone: float = 0.0):
    """``personality(...).d``: mean nearest-neighbour distance over valid finite steps. -> []."""
    hist_nn = jnp.asarray(hist_nn, dtype)
    seen = hist_mask & jnp.isfinite(hist_nn)
    n_seen = jnp.sum(seen)
    d = jnp.where(n_seen > 0, jnp.sum(jnp.where(seen, hist_nn, 0.0)) / jnp.maximum(n_seen, 1),
                  jnp.asarray(d_alone, dtype))
    return d.astype(dtype)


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


# ----------------------------------------------------------------------------- the map


def fast_build_maps(params: MapParams, cfg: MapConfig, obs, nbr, nbr_mask, person, seg, seg_mask, circ,
                    circ_mask, cand, cand_mask, dest) -> FeatureMap:
    """``feature_map.build_maps`` (same arguments, batched [B, ...]; ``person`` = (l, v, d)
    each [B], entries for terms that are off may be None) -> FeatureMap [B, ...], same bits."""
    if cand.shape[2] != cfg.horizon:
        raise ValueError(f"candidates have {cand.shape[2]} steps but cfg.horizon is {cfg.horizon}")
    g = cfg.grid
    dtype = params.w0.dtype
    B = obs.shape[0]
    obs = jnp.asarray(obs, dtype)
    nbr, nbr_mask = jnp.asarray(nbr, dtype), jnp.asarray(nbr_mask, bool)
    cand, cand_mask = jnp.asarray(cand, dtype), jnp.asarray(cand_mask, bool)
    dest = jnp.asarray(dest, dtype)
    l, v, d = person
    start = obs[:, -1]  # [B, 2]
    zeros = jnp.zeros((B,) + g.shape, dtype)
    f = obs.shape[1]

    if cfg.on("neighbours"):
        imp = jax.vmap(lambda o, n, m: influence(o, n, m, dt=cfg.dt))(obs, nbr, nbr_mask)
        decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=dtype)  # [f]
        vals = -params.nbr_scale * decay[None] * imp  # [B, K, f]
        vals = jnp.where(nbr_mask, vals, 0.0)
        K = nbr.shape[1]
        phi_in = scatter_cells(g, nbr.reshape(B, K * f, 2), vals.reshape(B, K * f))
    else:
        phi_in = zeros
    if cfg.on("candidates"):
        n = min(cand.shape[1], cfg.n_candidates)
        w = params.cand_w[:n][None] * jnp.asarray(cand_mask[:, :n], params.cand_w.dtype)  # [B, n]
        p = cand.shape[2]
        vals = jnp.broadcast_to(w[:, :, None], (B, n, p))
        phi_c = scatter_cells(g, cand[:, :n].reshape(B, n * p, 2), vals.reshape(B, n * p))
    else:
        phi_c = zeros
    if cfg.on("linearity"):
        lin = jax.vmap(lambda s, de, ll: linearity_cells(cfg, s, de, ll))(start, dest, jnp.asarray(l, dtype))
        phi_l = jnp.where(lin, params.mu, 0.0)
    else:
        phi_l = zeros
    if cfg.on("speed"):
        vv = jnp.asarray(v, dtype)
        phi_v = jnp.where(jax.vmap(lambda s, r: speed_cells(g, s, r, dtype))(start, vv * cfg.horizon), params.nu, 0.0)
    else:
        phi_v = zeros
    if cfg.on("min_distance"):
        dd = jnp.asarray(d, dtype)
        if cfg.dmin_reference == "neighbours":
            def one(nb, nm, di):
                pos, seen = _last_seen(nb, nm)
                return near_neighbour_cells(g, pos, seen, di, dtype)
            near = jax.vmap(one)(nbr, nbr_mask, dd)
        else:
            near = jax.vmap(lambda s, di: speed_cells(g, s, di, dtype))(start, dd)
        phi_dm = jnp.where(near & (dd > 0)[:, None, None], params.eta, 0.0)
    else:
        phi_dm = zeros

    terms = MapTerms(phi_in, phi_c, phi_l.astype(dtype), phi_v.astype(dtype), phi_dm.astype(dtype))
    weights = params.w0 + sum(terms)
    if cfg.on("obstacles"):
        passable = ~blocked_cells(cfg, jnp.asarray(seg, dtype), jnp.asarray(seg_mask, bool),
                                  jnp.asarray(circ, dtype), jnp.asarray(circ_mask, bool), dtype)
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


def fast_personalities(cfg: MapConfig, hist, hist_mask, hist_nn, *, f: int):
    """(l, v, d) each [B], only those the map's terms use (None for the others)."""
    hist = jnp.asarray(hist)
    hist_mask = jnp.asarray(hist_mask, bool)
    l = v = d = None
    if cfg.on("linearity"):
        pts, msk = pack_history(hist, hist_mask)
        l = jax.vmap(lambda p, m: personality_l(p, m, f=f))(pts, msk)
    if cfg.on("speed"):
        v = jax.vmap(personality_v)(hist, hist_mask)
    if cfg.on("min_distance"):
        d = jax.vmap(lambda m, n: personality_d(m, n, hist.dtype))(hist_mask, hist_nn)
    return l, v, d


def fast_query_maps(params: MapParams, mcfg: MapConfig, q: dict, cand, cand_mask):
    """``jax.vmap(model.query_map)``: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]
    -> (dest [B, 2], FeatureMap [B, ...]), the same bits. Jittable with ``mcfg`` static."""
    f = q["obs"].shape[1]
    person = fast_personalities(mcfg, q["hist"], q["hist_mask"], q["hist_nn"], f=f)
    dest_mask = cand_mask if mcfg.on("destination") else jnp.zeros_like(cand_mask)
    dest = jax.vmap(lambda o, c, m, n: predict_destination(params, mcfg, o, c, m, n))(
        q["obs"], cand, dest_mask, q["obs_steps"])
    fm = fast_build_maps(params, mcfg, q["obs"], q["nbr"], q["nbr_mask"], person, q["seg"], q["seg_mask"],
                         q["circ"], q["circ_mask"], cand, cand_mask, dest)
    return dest, fm


@functools.partial(jax.jit, static_argnames=("mcfg",))
def fast_query_maps_jit(params: MapParams, mcfg: MapConfig, q: dict, cand, cand_mask):
    """Jitted ``fast_query_maps``."""
    return fast_query_maps(params, mcfg, q, cand, cand_mask)
