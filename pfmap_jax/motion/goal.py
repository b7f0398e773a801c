"""The destination as a term of the map (the goal bowl) and the per-agent grid scale.

**Goal bowl** (``terminal_cost``). The cost-to-go starts from a terminal cost on every
passable cell instead of 0 at one target cell::

    T(c) = w_goal * |c - D|^2 / (2 sigma^2)      (c a cell centre in metres; +inf on obstacles)

so the relaxation gives ``V(a) = min_e [path cost(a -> e) + T(e)]`` and the descent ends
where path cost plus terminal cost is least: at D when nothing is in the way, at the best
reachable cell when D lies behind a wall (the pinned end had no answer there). For a
quadratic bowl only ``w_goal / sigma^2`` matters. ``pinned_cost`` is the hard end
(0 at D's cell, +inf elsewhere), kept by name (``goal="pinned"``).

**Grid scale** (``grid_scale``). The grid is fixed in cells (H x W); its metres per cell are
multiplied per agent by ``k >= 1`` so that D and ``margin`` metres beyond it fit (and the
walked distance along the heading). Path costs are homogeneous in length, so the
relaxation is unchanged when the step cost is multiplied by ``k``; geometry is divided by
``k`` (``maps.feature_map.build_map(..., scale=k)``). At ``k = 1`` everything equals the unscaled map.
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.grid import GridConfig

GOAL_MODES = ("region", "pinned")


def grid_scale(grid: GridConfig, dest, s_end, margin: float = 1.0):
    """Metres-per-cell factor k >= 1 so that D [2] (agent frame) and ``margin`` beyond it fit,
    and the walked distance s_end [] along the heading -> [] (``stop_gradient`` it when
    differentiating: it only sizes the grid)."""
    reach_x = grid.x_min + grid.rows * grid.cell  # far edge along the heading
    half_y = 0.5 * grid.cols * grid.cell
    need_x = jnp.maximum(jnp.maximum(dest[0], s_end), 0.0) + margin
    need_y = jnp.abs(dest[1]) + margin
    return jnp.maximum(1.0, jnp.maximum(need_x / reach_x, need_y / half_y))


def terminal_cost(grid: GridConfig, passable, dest, scale, w_goal, sigma):
    """Goal bowl [H, W] in path-cost units: ``w_goal |c - D|^2 / (2 sigma^2)`` with c the cell
    centres in metres (``scale`` x the grid's); +inf where not ``passable`` [H, W]."""
    c = grid.centres().astype(jnp.result_type(dest)) * scale
    rho2 = jnp.sum((c - dest) ** 2, -1) / (sigma * sigma)
    return jnp.where(passable, 0.5 * w_goal * rho2, jnp.inf)


def pinned_cost(grid: GridConfig, target_ij, dtype=jnp.float32):
    """The hard end (the paper's single destination cell): 0 at ``target_ij`` [2], +inf elsewhere -> [H, W]."""
    i = jnp.arange(grid.rows)[:, None]
    j = jnp.arange(grid.cols)[None, :]
    hit = (i == target_ij[0]) & (j == target_ij[1])
    return jnp.where(hit, 0.0, jnp.inf).astype(dtype)
