"""The map stage for one query: personality -> destination (eq. 14) -> feature map (eq. 13).

``query_map`` is the one definition, shared by the hard model (``model.predict_one``),
the soft relaxation (``tune``) and the host-side ``maps_for_batch`` (plots, bench), which
is ``query_map`` vmapped and jitted once (``query_maps``).

``MapConfig.neighbour_region`` restricts the neighbours (and the personal distance) to
METHOD.md s.2's rectangle (``maps.region``; default "all": the K nearest, today's rule).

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
from pfmap_jax.maps.personality import Personality, personality
from pfmap_jax.maps.region import region_distance, region_mask
from pfmap_jax.params import MapConfig, MapParams
from pfmap_jax.types import Batch, Query, query_arrays


class QueryMap(NamedTuple):
    """Output of the map stage for one query (leading ``[B]`` on every leaf when batched)."""

    fmap: FeatureMap  # weights [H, W], passable [H, W], target_ij [2], ...
    dest: jax.Array  # [2]  eq. 14 destination, agent frame
    person: Personality  # l, v, d: each []


def query_map(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask) -> QueryMap:
    """Personality, destination and feature map of one query.

    q: one query's ``Query`` (fields without the leading B), cand [k, p, 2] candidate
    futures in the query's frame, cand_mask [k]. Jittable with ``cfg`` static.
    """
    person = personality(q.hist, q.hist_mask, q.hist_nn, f=q.obs.shape[0])
    if cfg.neighbour_region != "all":  # METHOD.md s.2's rectangle (maps.region)
        person = person._replace(d=region_distance(q.obs, q.nbr, q.nbr_mask, cfg.neighbour_region))
        q = q._replace(nbr_mask=region_mask(q.obs, q.nbr, q.nbr_mask, cfg.neighbour_region))
    dest_mask = cand_mask if cfg.on("destination") else jnp.zeros_like(cand_mask)
    dest = predict_destination(params, cfg, q.obs, cand, dest_mask, q.obs_steps)
    fmap = build_map(
        params, cfg, q.obs, q.nbr, q.nbr_mask, tuple(person), q.seg, q.seg_mask,
        q.circ, q.circ_mask, cand, cand_mask, dest,
    )
    return QueryMap(fmap, dest, person)


@functools.partial(jax.jit, static_argnames=("cfg",))
def query_maps(params: MapParams, cfg: MapConfig, q: Query, cand, cand_mask) -> QueryMap:
    """``query_map`` over a batch: q fields [B, ...], cand [B, k, p, 2], cand_mask [B, k]."""
    return jax.vmap(functools.partial(query_map, params, cfg))(q, cand, cand_mask)


def maps_for_batch(params: MapParams, cfg: MapConfig, batch: Batch, cand, cand_mask) -> QueryMap:
    """Host-side convenience: ``query_maps`` of a ``Batch`` (agent frames).

    cand [B, k, p, 2] candidate futures in each query's frame, cand_mask [B, k]. Returns
    ``QueryMap(fmap, dest, person)``, every leaf with a leading [B].
    """
    return query_maps(params, cfg, query_arrays(batch), jnp.asarray(cand, jnp.float32), jnp.asarray(cand_mask, bool))
