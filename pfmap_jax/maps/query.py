"""The map stage of a batch: personality -> destination (eq. 14) -> feature map (eq. 13).

``batch_query_map`` is the one definition, run by the predictor (``models.pfmap``) on
``[B, ...]`` queries; ``query_map`` is a batch of one (the soft relaxation of ``tune``
differentiates it, vmapped); ``query_maps`` is ``batch_query_map`` jitted and
``maps_for_batch`` its host-side convenience (plots, bench). ``scaled_map`` is one query's
map on a grid scaled by ``scale`` (``pfmap_plus``'s tuner; the model calls
``feature_map.build_map(..., scale=...)`` on its batch).

``MapConfig.neighbour_region`` restricts the neighbours (and the personal distance) to
METHOD.md s.2's rectangle (``maps.region``; default "all": the K nearest).

Ablations switch map terms off by name (``MapConfig.terms``). Without the destination
term the path still needs an end: eq. 14 is then taken with the candidate weights set to
zero, i.e. the constant-speed point ``D_cs`` alone (documented, and reported as such).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.maps.destination import predict_destination
from pfmap_jax.maps.feature_map import FeatureMap, build_map
from pfmap_jax.maps.personality import Personality, personalities, personality
from pfmap_jax.maps.region import region_distance, region_mask
from pfmap_jax.params import MapConfig, MapParams
from pfmap_jax.types import Batch, Query, first, one_batch, query_arrays


class QueryMap(NamedTuple):
    """Output of the map stage (shapes without the leading [B] for one query)."""

    fmap: FeatureMap  # weights [B, H, W], passable [B, H, W], target_ij [B, 2], ...
    dest: jax.Array  # [B, 2]  eq. 14 destination, agent frame
    person: Personality  # l, v, d: each [B]


def batch_query_map(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask, person=None) -> QueryMap:
    """Personality, destination and feature map of a batch. Jittable with ``cfg`` static.

    q: ``Query`` fields [B, ...]; cand [B, k, p, 2] candidate futures in each query's frame;
    cand_mask [B, k]; person: the ``personalities`` of q when already known. Returns
    ``QueryMap`` [B, ...].
    """
    if person is None:
        person = personalities(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[1])
    if cfg.neighbour_region != "all":  # METHOD.md s.2's rectangle (maps.region)
        region = cfg.neighbour_region
        person = person._replace(d=jax.vmap(lambda o, n, m: region_distance(o, n, m, region))(q.obs, q.nbr, q.nbr_mask))
        q = q._replace(nbr_mask=jax.vmap(lambda o, n, m: region_mask(o, n, m, region))(q.obs, q.nbr, q.nbr_mask))
    dest_mask = cand_mask if cfg.on("destination") else jnp.zeros_like(cand_mask)
    dest = jax.vmap(lambda o, c, m, n: predict_destination(params, cfg, o, c, m, n))(
        q.obs, cand, dest_mask, q.obs_steps)
    fmap = build_map(params, cfg, q.obs, q.nbr, q.nbr_mask, tuple(person), q.seg, q.seg_mask,
                     q.circ, q.circ_mask, cand, cand_mask, dest)
    return QueryMap(fmap, dest, person)


def query_map(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask) -> QueryMap:
    """``batch_query_map`` of one query: q fields without the leading B, cand [k, p, 2],
    cand_mask [k]. (The personality is ``personality``'s, so that ``jax.vmap(query_map)``
    computes the batch's values: vmapped, a packed batch of one fuses differently.)"""
    person = personality(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[0])
    return first(batch_query_map(params, cfg, *one_batch((q, cand, cand_mask, person))))


@functools.partial(jax.jit, static_argnames=("cfg",))
def query_maps(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask) -> QueryMap:
    """Jitted ``batch_query_map``: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]."""
    return batch_query_map(params, cfg, q, cand, cand_mask)


def maps_for_batch(params: MapParams, cfg: MapConfig, batch: Batch, cand, cand_mask) -> QueryMap:
    """Host-side convenience: ``query_maps`` of a ``Batch`` (agent frames).

    cand [B, k, p, 2] candidate futures in each query's frame, cand_mask [B, k]. Returns
    ``QueryMap(fmap, dest, person)``, every leaf with a leading [B].
    """
    return query_maps(params, cfg, query_arrays(batch), jnp.asarray(cand, jnp.float32), jnp.asarray(cand_mask, bool))


def scaled_map(params: MapParams, cfg: MapConfig, q: Query, person: Personality, cand, cand_mask, dest,
               scale) -> FeatureMap:
    """One query's map on the grid scaled by ``scale`` [] (>= 1): ``build_map(..., scale=)``
    of a batch of one. q: one query's ``Query`` (agent frame, metres), person (l, v, d) in
    metres, cand [k, p, 2], cand_mask [k], dest [2] metres. Returns the ``FeatureMap`` in
    scaled-grid units (``target_ij`` is D's cell on the scaled grid)."""
    q, person, cand, cand_mask, dest, scale = one_batch((q, tuple(person), cand, cand_mask, dest, scale))
    return first(build_map(params, cfg, q.obs, q.nbr, q.nbr_mask, person, q.seg, q.seg_mask, q.circ,
                           q.circ_mask, cand, cand_mask, dest, scale=scale))
