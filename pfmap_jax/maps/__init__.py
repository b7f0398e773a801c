"""Stage: the probabilistic feature map of a batch of queries (paper section 3.2, METHOD.md s.4).

  ``influence``    ``Imp`` of a neighbour on the central agent (eqs. 1-2)
  ``personality``  the PEN features (l, v, d) from the long-term history
  ``destination``  eq. 14
  ``region``       METHOD.md s.2's neighbour rectangle
  ``feature_map``  eq. 13, every term, laid out for a batch (``build_map``)
  ``query``        the three above for a batch of ``Query`` (``batch_query_map``); one query
                   is a batch of one (``query_map``)
  ``memory``       scene memory

Public functions take ``[B, ...]``; per-agent pieces (``influence``, ``destination``,
``region``) are vmapped where the batch functions use them.
"""
from pfmap_jax.maps.destination import constant_speed_point, predict_destination, predict_destinations
from pfmap_jax.maps.feature_map import FeatureMap, MapTerms, build_map, with_infinities
from pfmap_jax.maps.influence import imp, neighbour_influence
from pfmap_jax.maps.personality import Personality, personalities
from pfmap_jax.maps.query import QueryMap, batch_query_map, maps_for_batch, query_map, query_maps

__all__ = [
    "FeatureMap",
    "MapTerms",
    "Personality",
    "QueryMap",
    "batch_query_map",
    "build_map",
    "constant_speed_point",
    "imp",
    "maps_for_batch",
    "neighbour_influence",
    "personalities",
    "predict_destination",
    "predict_destinations",
    "query_map",
    "query_maps",
    "with_infinities",
]
