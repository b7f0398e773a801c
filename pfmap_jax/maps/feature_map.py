"""The probabilistic feature map of section 3.2 (eq. 13), one agent at a time.

    w_ij = w0 + phi_in + phi_o + phi_c + phi_d + phi_l + phi_v + phi_dmin

``build_map`` is written for one query structure (agent frame: origin at the last
observed position, x along the heading); ``maps.batch.batch_build_map`` is its layout for
a batch. Each term is switched by ``cfg.terms``. The whole stage
for one ``Query`` (personality, eq. 14 destination, this map) is ``maps.query.query_map``.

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
* phi_o: segments and circles, ``cfg.obstacle_rule`` ("touch": every cell the obstacle
  meets; "centre": cell centre within half a cell of a segment / inside a circle).
* phi_c: ``cand_w[c] * (number of future steps of candidate c in the cell)``, for the
  first ``cfg.n_candidates`` candidates marked real.
* phi_l: +mu on cells with ``Linearity(i, j) <= l`` against the line from the start
  (``obs[-1]``) to ``dest`` (``cfg.linearity_rule``; none when ``dest`` is the start
  or ``l < 0``).
* phi_v: +nu on cells whose centre is within ``v * p`` (metres; v in m/step) of the start
  (METHOD reading: a radius, not the squared distance the formula literally writes).
* phi_dmin: eta (once, not per neighbour) on cells whose centre is within ``d`` of some
  neighbour's last seen position (figure 5f), only when ``d > 0``.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.maps.influence import neighbour_influence
from pfmap_jax.params import MapConfig, MapParams


class MapTerms(NamedTuple):
    """The finite additive terms of eq. 13, each [H, W] (zeros when switched off)."""

    neighbours: jax.Array  # [H, W]  phi_in (<= 0)
    candidates: jax.Array  # [H, W]  phi_c (>= 0)
    linearity: jax.Array  # [H, W]  phi_l (0 or mu)
    speed: jax.Array  # [H, W]  phi_v (0 or nu)
    min_distance: jax.Array  # [H, W]  phi_dmin (0 or eta)


class FeatureMap(NamedTuple):
    """One agent's map (leading ``[B]`` on every field when batched)."""

    weights: jax.Array  # [H, W]  finite: w0 + sum(terms)
    passable: jax.Array  # [H, W] bool  False where phi_o = -inf (all True when off)
    target_ij: jax.Array  # [2] int32  cell of the destination (phi_d = +inf), clipped into the grid
    target_inside: jax.Array  # [] bool  destination inside the rectangle (else target_ij is clipped)
    has_target: jax.Array  # [] bool  the destination term is on
    terms: MapTerms  # each [H, W]


def with_infinities(fm: FeatureMap):
    """The literal eq. 13 map: -inf on impassable cells, +inf on the target cell. [.., H, W].

    For plots and checks only: the target wins over an obstacle in the same cell.
    """
    w = jnp.where(fm.passable, fm.weights, -jnp.inf)
    i, j = fm.target_ij[..., 0], fm.target_ij[..., 1]
    H, W = fm.weights.shape[-2:]
    hit = (jnp.arange(H)[:, None] == i[..., None, None]) & (jnp.arange(W)[None, :] == j[..., None, None])
    return jnp.where(hit & fm.has_target[..., None, None], jnp.inf, w)


def _scatter(cfg: MapConfig, xy, vals):
    """Sum ``vals`` [...] into the cells of points ``xy`` [..., 2] -> [H, W]; outside points drop."""
    g = cfg.grid
    i, j, inside = g.cell_of(xy)
    flat = (i * g.cols + j).reshape(-1)
    v = jnp.where(inside, vals, 0.0).reshape(-1)
    return jnp.zeros(g.rows * g.cols, v.dtype).at[flat].add(v).reshape(g.shape)


def _norm(x):
    """|x| over the last axis (0 at 0, with a finite gradient there). For 2-vectors the two
    squares are added explicitly: XLA:CPU hands a reduction over a trailing axis of 2 to a
    library kernel that measured 4 ns per element on the [H, W, K] cell-to-neighbour
    distances of a vmapped map, against a loop fusion for the plain sum (same value: a sum
    of two terms does not depend on the order)."""
    sq = x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1] if x.shape[-1] == 2 else jnp.sum(x * x, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def obstacle_cells(cfg: MapConfig, seg, seg_mask, circ, circ_mask):
    """Blocked cells [H, W] bool. seg [S, 4] (x1, y1, x2, y2), circ [C, 3] (x, y, r)."""
    g = cfg.grid
    c = g.centres()  # [H, W, 2]
    cx, cy = c[..., 0][..., None], c[..., 1][..., None]  # [H, W, 1]
    ax, ay, bx, by = (seg[:, k] for k in range(4))  # [S]
    px, py, r = circ[:, 0], circ[:, 1], circ[:, 2]  # [C]
    m = cfg.obstacle_margin
    if cfg.obstacle_rule == "touch":
        # Obstacles lying exactly on a cell border block both sides: 10 um of slack
        # keeps float32 rounding from dropping them from both.
        h = 0.5 * g.cell + m + 1e-5
        # Separating axes of a segment and a square: x, y and the segment's normal.
        over_x = (jnp.minimum(ax, bx) <= cx + h) & (jnp.maximum(ax, bx) >= cx - h)
        over_y = (jnp.minimum(ay, by) <= cy + h) & (jnp.maximum(ay, by) >= cy - h)
        nx, ny = -(by - ay), bx - ax
        over_n = jnp.abs(nx * (cx - ax) + ny * (cy - ay)) <= h * (jnp.abs(nx) + jnp.abs(ny))
        seg_hit = over_x & over_y & over_n  # [H, W, S]
        qx = jnp.clip(px, cx - h, cx + h)  # nearest point of the square to the circle centre
        qy = jnp.clip(py, cy - h, cy + h)
        circ_hit = (qx - px) ** 2 + (qy - py) ** 2 <= r**2  # [H, W, C]
    else:
        dx, dy = bx - ax, by - ay
        len2 = dx * dx + dy * dy
        t = jnp.clip(((cx - ax) * dx + (cy - ay) * dy) / jnp.where(len2 > 0, len2, 1.0), 0.0, 1.0)
        ex, ey = cx - (ax + t * dx), cy - (ay + t * dy)
        seg_hit = ex * ex + ey * ey <= (0.5 * g.cell + m) ** 2
        circ_hit = (cx - px) ** 2 + (cy - py) ** 2 <= (r + m) ** 2
    return jnp.any(seg_hit & seg_mask, axis=-1) | jnp.any(circ_hit & circ_mask, axis=-1)


def neighbour_term(params: MapParams, cfg: MapConfig, obs, nbr, nbr_mask):
    """phi_in [H, W]. obs [f, 2], nbr [K, f, 2], nbr_mask [K, f]."""
    f = obs.shape[0]
    influence = neighbour_influence(obs, nbr, nbr_mask, dt=cfg.dt)  # [K, f]
    decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=obs.dtype)  # [f]  0.1^(f-t)
    vals = -params.nbr_scale * decay[None] * influence  # [K, f]
    return _scatter(cfg, nbr, jnp.where(nbr_mask, vals, 0.0))


def candidate_term(params: MapParams, cfg: MapConfig, cand, cand_mask):
    """phi_c [H, W]. cand [k, p, 2], cand_mask [k]: weighted one-hot visit counts."""
    n = min(cand.shape[0], cfg.n_candidates)
    w = params.cand_w[:n] * jnp.asarray(cand_mask[:n], params.cand_w.dtype)  # [n]
    vals = jnp.broadcast_to(w[:, None], cand[:n].shape[:2])  # [n, p]
    return _scatter(cfg, cand[:n], vals)


def linearity_cells(cfg: MapConfig, start, dest, l):
    """Cells [H, W] bool with Linearity(i, j) <= l against the segment start -> dest."""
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
    if cfg.linearity_rule == "band":
        lin = dev_cell / jnp.where(ok, length, 1.0) * 100.0
    else:  # cone
        lin = dev_cell / jnp.maximum(along + ext, 1e-6) * 100.0
    return ok & overlaps & (lin <= l)


def _last_seen(nbr, nbr_mask):
    """Last seen position [K, 2] and whether each neighbour was seen at all [K]."""
    f = nbr.shape[1]
    last = f - 1 - jnp.argmax(nbr_mask[:, ::-1], axis=1)  # [K]
    pos = jnp.take_along_axis(nbr, last[:, None, None], axis=1)[:, 0]  # [K, 2]
    return pos, jnp.any(nbr_mask, axis=1)


def build_map(
    params: MapParams,
    cfg: MapConfig,
    obs,
    nbr,
    nbr_mask,
    person,
    seg,
    seg_mask,
    circ,
    circ_mask,
    cand,
    cand_mask,
    dest,
) -> FeatureMap:
    """Feature map of one query structure (eq. 13). Jittable with ``cfg`` static.

    obs [f, 2], nbr [K, f, 2], nbr_mask [K, f], person (l, v, d) scalars, seg [S, 4],
    seg_mask [S], circ [C, 3], circ_mask [C], cand [k, p, 2], cand_mask [k], dest [2]
    (e.g. ``predict_destination``). Everything in the agent frame.
    """
    if cand.shape[1] != cfg.horizon:
        raise ValueError(f"candidates have {cand.shape[1]} steps but cfg.horizon is {cfg.horizon}")
    g = cfg.grid
    dtype = params.w0.dtype
    obs = jnp.asarray(obs, dtype)
    nbr, nbr_mask = jnp.asarray(nbr, dtype), jnp.asarray(nbr_mask, bool)
    cand, cand_mask = jnp.asarray(cand, dtype), jnp.asarray(cand_mask, bool)
    dest = jnp.asarray(dest, dtype)
    l, v, d = (jnp.asarray(x, dtype) for x in person)
    start = obs[-1]
    centres = g.centres().astype(dtype)  # [H, W, 2]
    zeros = jnp.zeros(g.shape, dtype)

    phi_in = neighbour_term(params, cfg, obs, nbr, nbr_mask) if cfg.on("neighbours") else zeros
    phi_c = candidate_term(params, cfg, cand, cand_mask) if cfg.on("candidates") else zeros
    phi_l = (
        jnp.where(linearity_cells(cfg, start, dest, l), params.mu, 0.0) if cfg.on("linearity") else zeros
    )
    if cfg.on("speed"):
        phi_v = jnp.where(_norm(centres - start) <= v * cfg.horizon, params.nu, 0.0)
    else:
        phi_v = zeros
    if cfg.on("min_distance"):
        if cfg.dmin_reference == "neighbours":
            pos, seen = _last_seen(nbr, nbr_mask)  # [K, 2], [K]
            # any seen neighbour within d: the nearest one's distance (sqrt is monotone, so
            # the root of the least square is the least root: the same test, one root per cell)
            rel = centres[:, :, None, :] - pos[None, None]  # [H, W, K, 2]
            sq = jnp.min(jnp.where(seen, rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1], jnp.inf), axis=-1)
            near = jnp.sqrt(sq) <= d  # [H, W]
        else:
            near = _norm(centres - start) <= d
        phi_dm = jnp.where(near & (d > 0), params.eta, 0.0)
    else:
        phi_dm = zeros

    terms = MapTerms(phi_in, phi_c, phi_l.astype(dtype), phi_v.astype(dtype), phi_dm.astype(dtype))
    weights = params.w0 + sum(terms)
    if cfg.on("obstacles"):
        passable = ~obstacle_cells(cfg, jnp.asarray(seg, dtype), jnp.asarray(seg_mask, bool),
                                   jnp.asarray(circ, dtype), jnp.asarray(circ_mask, bool))
    else:
        passable = jnp.ones(g.shape, bool)
    ti, tj, inside = g.cell_of(dest)
    return FeatureMap(
        weights=weights,
        passable=passable,
        target_ij=jnp.stack([ti, tj]).astype(jnp.int32),
        target_inside=inside,
        has_target=jnp.asarray(cfg.on("destination")),
        terms=terms,
    )
