"""Eq. 13's map on a grid whose metres per cell are scaled per agent (``pfmap_plus``).

The grid stays H x W cells; its cells are ``scale`` times the configured size, so a fast
walker's destination and the obstacles beyond 7 m reach the map. Every
length the map reads is divided by ``scale`` (positions, candidate futures, destination,
obstacle segments and circles, the speed radius ``v p`` and the personal distance ``d``),
which is the same map in units of the scaled cell. Only the neighbour influence ``Imp``
(eqs. 1-2) depends on lengths non-linearly: it is taken in metres first, and only the cells
it lands in are scaled. The path stage prices a step in metres by multiplying the step cost
by ``scale`` (``motion_model``).

At ``scale = 1`` this is ``feature_map.build_map`` bit for bit (tested). ``batch_scaled_map``
is ``scaled_map`` vmapped, bit for bit, on the batch layouts of ``maps.batch``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfmap_jax.maps.batch import batch_build_map
from pfmap_jax.maps.batch_terms import neighbour_imp, scatter_cells
from pfmap_jax.maps.feature_map import FeatureMap, _scatter, build_map
from pfmap_jax.maps.influence import neighbour_influence
from pfmap_jax.maps.personality import Personality
from pfmap_jax.params import MapConfig, MapParams
from pfmap_jax.types import Query


def scaled_map(params: MapParams, cfg: MapConfig, q: Query, person: Personality, cand, cand_mask, dest,
               scale) -> FeatureMap:
    """The map of one query on the grid scaled by ``scale`` [] (>= 1).

    q: one query's ``Query`` (agent frame, metres), person (l, v, d) in metres, cand [k, p, 2],
    cand_mask [k], dest [2] metres. Returns the ``FeatureMap`` in scaled-grid units
    (``target_ij`` is D's cell on the scaled grid).
    """
    inv = 1.0 / scale
    rest = cfg.without("neighbours") if cfg.on("neighbours") else cfg
    fm = build_map(params, rest, q.obs * inv, q.nbr * inv, q.nbr_mask, (person.l, person.v * inv, person.d * inv),
                   q.seg * inv, q.seg_mask, q.circ * inv, q.circ_mask, cand * inv, cand_mask, dest * inv)
    if not cfg.on("neighbours"):
        return fm
    f = q.obs.shape[0]
    influence = neighbour_influence(q.obs, q.nbr, q.nbr_mask, dt=cfg.dt)  # [K, f], in metres
    decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=q.obs.dtype)  # as feature_map.neighbour_term
    vals = -params.nbr_scale * decay[None] * influence
    phi_in = _scatter(cfg, q.nbr * inv, jnp.where(q.nbr_mask, vals, 0.0))
    terms = fm.terms._replace(neighbours=phi_in)
    return fm._replace(weights=params.w0 + sum(terms), terms=terms)


def batch_scaled_map(params: MapParams, cfg: MapConfig, q: Query, person: Personality, cand, cand_mask, dest,
                     scale) -> FeatureMap:
    """``scaled_map`` over a batch, the same bits: q fields [B, ...], person (l, v, d) [B] each,
    cand [B, k, p, 2], cand_mask [B, k], dest [B, 2], scale [B] -> FeatureMap [B, ...]
    (``maps.batch.batch_build_map`` on the scaled inputs; the influence by
    ``batch_terms.neighbour_imp``, scattered by ``batch_terms.scatter_cells``)."""
    inv = 1.0 / scale  # [B]
    i2, i3, i4 = inv[:, None], inv[:, None, None], inv[:, None, None, None]
    rest = cfg.without("neighbours") if cfg.on("neighbours") else cfg
    l, v, d = person
    fm = batch_build_map(params, rest, q.obs * i3, q.nbr * i4, q.nbr_mask, (l, v * inv, d * inv), q.seg * i3,
                         q.seg_mask, q.circ * i3, q.circ_mask, cand * i4, cand_mask, dest * i2)
    if not cfg.on("neighbours"):
        return fm
    B, K, f = q.nbr_mask.shape
    influence = jax.vmap(lambda o, n, m: neighbour_imp(o, n, m, dt=cfg.dt))(q.obs, q.nbr, q.nbr_mask)  # [B, K, f]
    decay = params.nbr_decay ** jnp.arange(f - 1, -1, -1, dtype=q.obs.dtype)
    vals = -params.nbr_scale * decay[None] * influence
    phi_in = scatter_cells(cfg.grid, (q.nbr * i4).reshape(B, K * f, 2),
                           jnp.where(q.nbr_mask, vals, 0.0).reshape(B, K * f))
    terms = fm.terms._replace(neighbours=phi_in)
    return fm._replace(weights=params.w0 + sum(terms), terms=terms)
