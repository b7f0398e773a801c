"""Stage: fast matching of query structures against the crowd database (section 3.1.1).

similarity (``Res``), index (``Matcher``, ``match`` and its modes), brute, ranges (the paper's
range search), pruned (LAESA), candidates (top-k futures, Sim-k weights, the matcher cache).
Host loops over fixed-size jitted kernels over a ``types.Database``."""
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
