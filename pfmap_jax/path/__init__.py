"""Stage: the shortest path through a feature map (paper section 3.3, METHOD.md s.5).

One module per concept, imported in this order (each only imports those above it):

  ``cost``       the 8-neighbourhood, step lengths, the cell cost transform
  ``relax``      Bellman-Ford cost-to-go: to a target (``distance_to_target``) or from a
                 terminal cost (``relax_from``), their batch rule, ``relax_batch`` on every CPU
  ``walk``       the greedy descent and the arc-length walk for a batch (``batch_paths``),
                 and the descent that stops where moving no longer pays (``stopping_descent``)
  ``shortcut``   any-angle shortcutting of a batch of paths (``batch_shortcut_paths``)
  ``solve``      weights to trajectories for a batch (``shortest_paths``; one agent: ``shortest_path_predict``)
  ``sample``     paths drawn from the Boltzmann policy of a cost-to-go (the map sampler)
  ``soft``       the differentiable relaxation used by ``tune`` (to a target, and with a stop action)
  ``reference``  NumPy heapq and SciPy Dijkstra references (host-side, not imported here)

Shapes: one grid is [H, W] (``grid.GridConfig``: 35 x 18 cells of 0.2 m by default); a
batch [B, H, W]; trajectories [B, p, 2] in the agent frame.
"""
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, OFFSETS, cell_cost, step_lengths
from pfmap_jax.path.relax import distance_to_target, relax_batch, relax_from, relax_once
from pfmap_jax.path.shortcut import batch_shortcut_paths
from pfmap_jax.path.soft import SoftPathResult, soft_path_predict
from pfmap_jax.path.solve import PathResult, shortest_path_predict, shortest_paths
from pfmap_jax.path.walk import Descent, batch_paths, cell_path, resample_polyline, stopping_descent

__all__ = [
    "DEFAULT_FLOOR",
    "DEFAULT_TEMPERATURE",
    "Descent",
    "OFFSETS",
    "PathResult",
    "SoftPathResult",
    "batch_paths",
    "batch_shortcut_paths",
    "cell_cost",
    "cell_path",
    "distance_to_target",
    "relax_batch",
    "relax_from",
    "relax_once",
    "resample_polyline",
    "shortest_path_predict",
    "shortest_paths",
    "soft_path_predict",
    "step_lengths",
    "stopping_descent",
]
