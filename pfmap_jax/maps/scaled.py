"""Eq. 13's map on a grid whose metres per cell are scaled per agent (``pfmap_plus``).

The grid stays H x W cells; its cells are ``scale`` times the configured size, so a fast
walker's destination and the obstacles beyond 7 m reach the map (issue 11, item 5a). Every
length the map reads is divided by ``scale`` (positions, candidate futures, destination,
obstacle segments and circles, the speed radius ``v p`` and the personal distance ``d``),
which is the same map in units of the scaled cell. Only the neighbour influence ``Imp``
(eqs. 1-2) depends on lengths non-linearly: it is taken in metres first, and only the cells
it lands in are scaled. The path stage prices a step in metres by multiplying the step cost
by ``scale`` (``motion_model``).

At ``scale = 1`` this is ``feature_map.build_map`` bit for bit (tested).
"""
from __future__ import annotations

import jax.numpy as jnp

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
