"""Stage: the probabilistic feature map of one query (paper section 3.2, METHOD.md s.4).

  ``influence``    ``Imp`` of a neighbour on the central agent (eqs. 1-2)
  ``personality``  the PEN features (l, v, d) from the long-term history
  ``destination``  eq. 14
  ``feature_map``  eq. 13, every term, for one query (``build_map``)
  ``query``        the three above for one ``Query`` (``query_map``), and vmapped
  ``batch_terms``  grid kernels of the batched stage (separable discs, flat scatters, obstacles)
  ``batch``        ``query_map`` laid out for a whole batch (``batch_query_map``: the
                   predictor's; the same bits)

Every kernel is written for one agent and vmapped at the stage boundary, except the
``batch*`` modules: the predictor's layout of the same work for a whole batch.
"""
from pfmap_jax.maps.batch import batch_query_map
from pfmap_jax.maps.destination import constant_speed_point, predict_destination, predict_destinations
from pfmap_jax.maps.feature_map import FeatureMap, MapTerms, build_map, with_infinities
from pfmap_jax.maps.influence import imp, neighbour_influence
from pfmap_jax.maps.personality import Personality, personalities
from pfmap_jax.maps.query import QueryMap, maps_for_batch, query_map, query_maps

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
