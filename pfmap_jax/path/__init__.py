"""Stage: the shortest path through a feature map (paper section 3.3, METHOD.md s.5).

One module per concept, imported in this order (each only imports those above it):

  ``cost``       the 8-neighbourhood, step lengths, the cell cost transform
  ``relax``      Bellman-Ford cost-to-go (``distance_to_target``) and its vmap batch rule
  ``sweeping``   Gauss-Seidel fast sweeping (same fixed point; reuses relax's batch rule)
  ``walk``       greedy descent (``extract_path``) and the arc-length walk
  ``solve``      one agent end to end (``shortest_path_predict``), ``distances(method=)``
  ``terminal``   the cost-to-go from a terminal cost (``relax_from``, with its batch rule) and
                 the descent that stops where moving no longer pays (``descend``; ``pfmap_plus``)
  ``smoothing``  any-angle shortcutting of a cell path (``pfmap_plus``)
  ``soft``       the differentiable relaxation used by ``tune``
  ``host``       ``relax_batch``: a batch of grids from concurrent threads (host-side)
  ``reference``  NumPy heapq and SciPy Dijkstra references (host-side, not imported here)

Every kernel is written for ONE grid and vmapped at the stage boundary.
"""
from pfmap_jax.path.cost import (
    DEFAULT_FLOOR,
    DEFAULT_TEMPERATURE,
    OFFSETS,
    STEP_UNITS,
    cell_cost,
    impassable_mask,
    neighbour_step_values,
    shift_from,
    step_lengths,
)
from pfmap_jax.path.host import relax_batch
from pfmap_jax.path.relax import SUB_BLOCK, distance_one, distance_to_target, relax_once, with_batch_rule
from pfmap_jax.path.smoothing import shortcut_walk
from pfmap_jax.path.soft import SoftPathResult, batched_soft_path, soft_path_predict
from pfmap_jax.path.solve import PathResult, batched_shortest_path, distances, shortest_path_predict, solve_path
from pfmap_jax.path.sweeping import sweeping_distance_to_target
from pfmap_jax.path.terminal import Descent, descend, relax_from, relax_from_one
from pfmap_jax.path.walk import extract_path, resample_polyline, walk_path

__all__ = [
    "DEFAULT_FLOOR",
    "DEFAULT_TEMPERATURE",
    "Descent",
    "OFFSETS",
    "PathResult",
    "STEP_UNITS",
    "SUB_BLOCK",
    "SoftPathResult",
    "batched_shortest_path",
    "batched_soft_path",
    "cell_cost",
    "descend",
    "distance_one",
    "distance_to_target",
    "distances",
    "extract_path",
    "impassable_mask",
    "neighbour_step_values",
    "relax_batch",
    "relax_from",
    "relax_from_one",
    "relax_once",
    "resample_polyline",
    "shift_from",
    "shortcut_walk",
    "shortest_path_predict",
    "soft_path_predict",
    "solve_path",
    "step_lengths",
    "sweeping_distance_to_target",
    "walk_path",
    "with_batch_rule",
]
