"""Stage: fast matching of query structures against the crowd database (section 3.1.1).

  ``similarity``  ``Res(Q, A)``: descriptors and distances (after Lerner et al. 2007)
  ``index``       the index (``Matcher``, ``build_matcher``) and the top-k modes (``match``)
  ``brute``       brute force: every structure scored by one product per database chunk
  ``ranges``      the paper's range search: contiguous slabs, or gathered slots (capacity)
  ``pruned``      brute force's answer with triangle-inequality (LAESA) pruning, certified
  ``candidates``  the top-k futures of a batch, the Sim-k weights, the matcher cache

Host loops over fixed-size jitted kernels; the database type is ``types.Database``.
"""
from pfmap_jax.matching.candidates import SIM_WEIGHTS, matcher_for, rows_without, sim_weights
from pfmap_jax.matching.index import MATCH_MODES, Matcher, MatchResult, build_matcher, farthest_point_sampling, match
from pfmap_jax.matching.similarity import DescriptorConfig, batch_descriptors, descriptor_dim, descriptors

__all__ = [
    "DescriptorConfig",
    "MATCH_MODES",
    "MatchResult",
    "Matcher",
    "SIM_WEIGHTS",
    "batch_descriptors",
    "build_matcher",
    "descriptor_dim",
    "descriptors",
    "farthest_point_sampling",
    "match",
    "matcher_for",
    "rows_without",
    "sim_weights",
]
