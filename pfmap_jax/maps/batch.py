"""The map stage for a batch: personality -> destination (eq. 14) -> feature map (eq. 13),
the same bits as ``maps.query.query_map`` vmapped, several times faster on XLA:CPU.

``query_map`` (one agent) stays the definition: the soft relaxation differentiates it, and
the tests compare this module with it on every field (``tests/maps/test_batch_maps.py``). The
predictor (``model.predict_chunk``) runs ``batch_query_map``. What differs is only how the
work is laid out (the grid kernels are in ``maps.batch_terms``); here:

* personality: the old kernel argsorted the 64-step history mask (a sort per query) to pack
  the valid points at the end; the stable order of a boolean mask is a closed form (prefix
  counts), applied by one flat scatter (``pack_history``). The segments' linearity is the
  old ``segment_linearity`` on the packed points. (Closed forms of its first/last valid
  point, which a packed segment allows, changed XLA's fusion of the chord arithmetic and
  moved l by an ulp on partial segments: measured on random gapped histories.)
* every term of eq. 13 is computed once for the batch, not vmapped per agent.

Dtypes: float32 values (``params.w0.dtype``), int32 indices and counts, bool masks, as in
``maps.feature_map``; the bit equality is with that float32 kernel.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pfmap_jax.maps.batch_terms import (blocked_cells, near_neighbour_cells, neighbour_imp, prefix_count,
                                        scatter_cells, speed_cells)
from pfmap_jax.maps.destination import predict_destination
from pfmap_jax.maps.feature_map import FeatureMap, MapTerms, _last_seen, linearity_cells
from pfmap_jax.maps.personality import Personality, segment_linearity
from pfmap_jax.maps.region import region_distance, region_mask
from pfmap_jax.params import MapConfig, MapParams
from pfmap_jax.types import Query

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


def personality_l(pts, msk, *, f: int = 8, min_points: int = 3, still_eps: float = 1e-4):
    """``personality(...).l`` of one agent from its packed history (``pack_history``):
    pts [L, 2], msk [L] -> []."""
    L = pts.shape[0]
    n_seg = -(-L // f)
    pad = n_seg * f - L
    pts = jnp.concatenate([jnp.zeros((pad, 2), pts.dtype), pts], axis=0).reshape(n_seg, f, 2)
    msk = jnp.concatenate([jnp.zeros((pad,), bool), msk], axis=0).reshape(n_seg, f)
    lin = jax.vmap(lambda p, m: segment_linearity(p, m, still_eps=still_eps))(pts, msk)  # [n_seg]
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


# ----------------------------------------------------------------------------- the map


def batch_build_map(params: MapParams, cfg: MapConfig, obs, nbr, nbr_mask, person, seg, seg_mask, circ,
                    circ_mask, cand, cand_mask, dest) -> FeatureMap:
    """``feature_map.build_maps`` without the vmap: the same arguments, each with a leading [B]
    (``person`` = (l, v, d) each [B]) -> FeatureMap [B, ...], the same bits. Jittable with
    ``cfg`` static."""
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
        imp = jax.vmap(lambda o, n, m: neighbour_imp(o, n, m, dt=cfg.dt))(obs, nbr, nbr_mask)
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


def batch_personality(hist, hist_mask, hist_nn, *, f: int) -> Personality:
    """``maps.personality.personalities`` (default keywords), the same bits: hist [B, L, 2],
    hist_mask [B, L], hist_nn [B, L] -> Personality, [B] each. Inside a jitted caller XLA drops
    a feature no output reads (the map reads l, v and d only when their terms are on)."""
    if f < 2:
        raise ValueError(f"segment length f must be >= 2, got {f}")
    hist = jnp.asarray(hist)
    hist_mask = jnp.asarray(hist_mask, bool)
    pts, msk = pack_history(hist, hist_mask)
    l = jax.vmap(lambda p, m: personality_l(p, m, f=f))(pts, msk)
    v = jax.vmap(personality_v)(hist, hist_mask)
    d = jax.vmap(lambda m, n: personality_d(m, n, hist.dtype))(hist_mask, hist_nn)
    return Personality(l, v, d)


def batch_query_map(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask):
    """``query_map`` over a batch: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k] ->
    (fmap: FeatureMap [B, ...], dest [B, 2], person: Personality [B] each), the fields of
    ``maps.query.QueryMap``, the same bits as ``jax.vmap(query_map)``. Jittable with ``cfg``
    static."""
    person = batch_personality(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[1])
    if cfg.neighbour_region != "all":  # as query_map: METHOD.md s.2's rectangle (maps.region)
        region = cfg.neighbour_region
        person = person._replace(d=jax.vmap(lambda o, n, m: region_distance(o, n, m, region))(q.obs, q.nbr, q.nbr_mask))
        q = q._replace(nbr_mask=jax.vmap(lambda o, n, m: region_mask(o, n, m, region))(q.obs, q.nbr, q.nbr_mask))
    dest_mask = cand_mask if cfg.on("destination") else jnp.zeros_like(cand_mask)
    dest = jax.vmap(lambda o, c, m, n: predict_destination(params, cfg, o, c, m, n))(
        q.obs, cand, dest_mask, q.obs_steps)
    fmap = batch_build_map(params, cfg, q.obs, q.nbr, q.nbr_mask, tuple(person), q.seg, q.seg_mask,
                           q.circ, q.circ_mask, cand, cand_mask, dest)
    return fmap, dest, person


@functools.partial(jax.jit, static_argnames=("cfg",))
def batch_query_maps(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask):
    """Jitted ``batch_query_map``."""
    return batch_query_map(params, cfg, q, cand, cand_mask)
