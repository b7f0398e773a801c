"""Stage: the shortest path through a feature map (paper section 3.3, METHOD.md s.5).

One module per concept:

  ``cost``       the 8-neighbourhood, step lengths, the cell cost transform
  ``relax``      Bellman-Ford cost-to-go (``distance_to_target``) and its vmap batch rule
  ``walk``       the greedy descent and the arc-length walk for a batch (``batch_paths``)
  ``shortcut``   any-angle shortcutting of a batch of paths (``batch_shortcut_paths``)
  ``solve``      weights to trajectories for a batch (``shortest_paths``; one agent: ``shortest_path_predict``)
  ``terminal``   the cost-to-go from a terminal cost (``relax_from``, with its batch rule) and
                 the descent that stops where moving no longer pays (``descend``; ``pfmap_plus``)
  ``sample``     paths drawn from the Boltzmann policy of a cost-to-go (the map sampler)
  ``soft``       the differentiable relaxation used by ``tune``
  ``host``       ``relax_batch``: a batch of grids from concurrent threads (host-side)
  ``reference``  NumPy heapq and SciPy Dijkstra references (host-side, not imported here)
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
from pfmap_jax.path.shortcut import batch_shortcut_paths
from pfmap_jax.path.soft import SoftPathResult, batched_soft_path, soft_path_predict
from pfmap_jax.path.solve import PathResult, shortest_path_predict, shortest_paths
from pfmap_jax.path.terminal import Descent, descend, relax_from, relax_from_one
from pfmap_jax.path.walk import T_CELLS, batch_paths, cell_path, resample_polyline

__all__ = [
    "DEFAULT_FLOOR",
    "DEFAULT_TEMPERATURE",
    "Descent",
    "OFFSETS",
    "PathResult",
    "STEP_UNITS",
    "SUB_BLOCK",
    "SoftPathResult",
    "T_CELLS",
    "batch_paths",
    "batch_shortcut_paths",
    "batched_soft_path",
    "cell_cost",
    "cell_path",
    "descend",
    "distance_one",
    "distance_to_target",
    "impassable_mask",
    "neighbour_step_values",
    "relax_batch",
    "relax_from",
    "relax_from_one",
    "relax_once",
    "resample_polyline",
    "shift_from",
    "shortest_path_predict",
    "shortest_paths",
    "soft_path_predict",
    "step_lengths",
    "with_batch_rule",
]
