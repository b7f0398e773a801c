"""The hard path stage end to end, for a batch: weights -> cell cost -> distances -> trajectory.

The predicted trajectory is the cheapest 8-connected path from each agent's cell to its
destination cell (paper section 3.3, METHOD.md s.5), walked in ``p`` steps (``path.walk``),
optionally shortcut (``path.shortcut``). ``shortest_path_predict`` is one agent, a batch
of one.

Shapes: weights [B, H, W] float32 (may hold -inf obstacles and +inf at the destination),
passable [B, H, W] bool, start_xy, target_xy [B, 2] agent frame (cells by ``grid.cell_of``,
clipped into the grid), scale [] shared.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, cell_cost
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.shortcut import batch_shortcut_paths
from pfmap_jax.path.walk import batch_paths


class PathResult(NamedTuple):
    """Output of ``shortest_paths`` ([B] leading; none for ``shortest_path_predict``)."""

    traj: jax.Array  # [B, p, 2] predicted positions, agent frame
    reached: jax.Array  # [B] bool  the path reached the target (False: straight-line fallback)
    iterations: jax.Array  # [B] int32  Bellman-Ford sweeps until convergence


def shortest_paths(weights, passable, start_xy, target_xy, grid: GridConfig, p: int, scale=1.0, *, shortcut: bool = False,
          temperature: float = DEFAULT_TEMPERATURE, floor: float = DEFAULT_FLOOR) -> PathResult:
    """Cheapest paths from start to target walked in p steps, for a batch (module docstring).

    Returns ``PathResult(traj [B, p, 2], reached [B], iterations [B])``. When not reached
    (unreachable target or impassable start cell) ``traj`` is the straight line from
    ``start_xy`` to ``target_xy`` walked in ``p`` uniform steps.
    """
    cost = jax.vmap(lambda w, ok: cell_cost(w, ok, scale, temperature=temperature, floor=floor))(weights, passable)
    ti, tj, _ = grid.cell_of(target_xy)
    dist, iters = jax.vmap(lambda c, t: distance_to_target(c, t, cell=grid.cell))(cost, jnp.stack([ti, tj], -1))
    traj, reached = (batch_shortcut_paths if shortcut else batch_paths)(dist, cost, start_xy, target_xy, grid, p)
    return PathResult(traj, reached, iters)


@functools.partial(jax.jit, static_argnames=("grid", "p", "shortcut", "temperature", "floor"))
def shortest_path_predict(weights, passable, start_xy, target_xy, grid: GridConfig, p: int, scale=1.0, *,
                          shortcut: bool = False, temperature: float = DEFAULT_TEMPERATURE,
                          floor: float = DEFAULT_FLOOR) -> PathResult:
    """``shortest_paths`` for one agent: weights, passable [H, W], start_xy, target_xy [2] ->
    ``PathResult(traj [p, 2], reached [], iterations [])``."""
    one = jax.tree.map(lambda x: jnp.asarray(x)[None], (weights, passable, start_xy, target_xy))
    out = shortest_paths(*one, grid, p, scale, shortcut=shortcut, temperature=temperature, floor=floor)
    return jax.tree.map(lambda x: x[0], out)
