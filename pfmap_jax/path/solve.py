"""The hard path of one agent, end to end: cost map -> distances -> cell path -> trajectory.

The predicted trajectory is the cheapest 8-connected path from the agent's cell to the
destination cell (paper section 3.3, METHOD.md s.5), walked in ``p`` steps. Written for
ONE grid and vmapped once at the boundary (``batched_shortest_path``). ``distances`` picks
the relaxation by name (Bellman-Ford sweeps or Gauss-Seidel fast sweeping).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.errors import DataError
from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import DEFAULT_FLOOR, DEFAULT_TEMPERATURE, cell_cost
from pfmap_jax.path.relax import distance_to_target
from pfmap_jax.path.sweeping import sweeping_distance_to_target
from pfmap_jax.path.walk import extract_path, walk_path

RELAXATIONS = ("jacobi", "sweeping")


class PathResult(NamedTuple):
    """Output of ``shortest_path_predict`` (leading ``[B]`` when batched)."""

    traj: jax.Array  # [p, 2] predicted positions, agent frame
    reached: jax.Array  # [] bool  the path reached the target (False: straight-line fallback)
    iterations: jax.Array  # [] int32  Bellman-Ford sweeps until convergence


@functools.partial(jax.jit, static_argnames=("grid", "p", "temperature", "floor"))
def shortest_path_predict(
    weights,
    passable,
    start_xy,
    target_xy,
    grid: GridConfig,
    p: int,
    scale=1.0,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
) -> PathResult:
    """Predicted trajectory for one agent: cheapest path from start to target, walked in p steps.

    weights [H, W] (may hold -inf obstacles and +inf at the destination), passable [H, W] bool,
    start_xy [2], target_xy [2] agent frame (cells via ``grid.cell_of``, clipped into the grid),
    scale [] array. Returns ``PathResult(traj [p, 2], reached [], iterations [])``. When not
    reached (unreachable target or impassable start cell) ``traj`` is the straight line from
    ``start_xy`` to ``target_xy`` walked in ``p`` uniform steps.
    """
    cost, cells, length, reached, iters = solve_path(
        weights, passable, start_xy, target_xy, grid, scale, temperature=temperature, floor=floor
    )
    traj = walk_path(cells, length, start_xy, target_xy, grid, p)
    return PathResult(traj, reached, iters)


def solve_path(weights, passable, start_xy, target_xy, grid: GridConfig, scale=1.0, *,
               temperature: float = DEFAULT_TEMPERATURE, floor: float = DEFAULT_FLOOR):
    """Cost map, converged distances and the extracted cell path of one agent.

    Returns (cost [H, W], cells [H*W, 2], length [], reached [], iterations []); the
    start and target cells are ``grid.cell_of`` of the points, clipped into the grid.
    """
    cost = cell_cost(weights, passable, scale, temperature=temperature, floor=floor)
    si, sj, _ = grid.cell_of(jnp.asarray(start_xy))
    ti, tj, _ = grid.cell_of(jnp.asarray(target_xy))
    start_ij, target_ij = jnp.stack([si, sj]), jnp.stack([ti, tj])
    dist, iters = distance_to_target(cost, target_ij, cell=grid.cell)
    cells, length, reached = extract_path(dist, cost, start_ij, target_ij, cell=grid.cell)
    return cost, cells, length, reached, iters


@functools.partial(jax.jit, static_argnames=("grid", "p", "temperature", "floor"))
def batched_shortest_path(
    weights,
    passable,
    start_xy,
    target_xy,
    grid: GridConfig,
    p: int,
    scale=1.0,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
) -> PathResult:
    """``shortest_path_predict`` over a batch.

    weights [B, H, W], passable [B, H, W], start_xy [B, 2], target_xy [B, 2], scale [] shared.
    Returns ``PathResult(traj [B, p, 2], reached [B], iterations [B])``.
    """
    def one(w, ok, s, t, sc):
        return shortest_path_predict(
            w, ok, s, t, grid, p, sc, temperature=temperature, floor=floor
        )

    return jax.vmap(one, in_axes=(0, 0, 0, 0, None))(weights, passable, start_xy, target_xy, scale)


def distances(cost, target_ij, *, cell: float = 0.2, method: str = "jacobi"):
    """Cost-to-go to ``target_ij``, by the chosen relaxation. -> (dist [H, W], count [] int32).

    ``method="jacobi"``: ``distance_to_target`` (Bellman-Ford sweeps; count = sweeps).
    ``method="sweeping"``: ``path.sweeping.sweeping_distance_to_target`` (Gauss-Seidel
    fast sweeping; count = rounds of a downward + upward pass). Both converge to the same
    shortest distances (up to float rounding of path sums, relative ~1e-7) and both are
    jittable and vmappable.
    """
    if method == "jacobi":
        return distance_to_target(cost, target_ij, cell=cell)
    if method == "sweeping":
        return sweeping_distance_to_target(cost, target_ij, cell=cell)
    raise DataError(f"unknown method {method!r} (expected one of {', '.join(RELAXATIONS)})")

