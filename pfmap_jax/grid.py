"""Geometry of the feature-map grid (static configuration), ``safe_norm`` and ``materialise``.

The 7 m x 3.5 m rectangle ahead of the agent in 0.2 m cells: row ``i`` spans ``x in
[x_min + i cell, x_min + (i + 1) cell)``, column ``j`` likewise in y; 35 rows (x 0..7 m) by 18
columns (y -1.8..1.8 m), the agent in row 0, column 9."""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np


def safe_norm(x, axis: int = -1):
    """Euclidean norm over ``axis``, 0 with a finite (zero) gradient at 0. x [..., 2] -> [...]."""
    sq = jnp.sum(x * x, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def materialise(x):
    """``x`` itself as its own kernel (a product reduction with 1 over a new leading axis:
    exact, and a fusion root on XLA:CPU), so that no consumer fuses its producers: none
    FMA-contracts them or recomputes them per element. (``lax.optimization_barrier`` does not
    survive XLA:CPU's pipeline as a fusion boundary.)"""
    return jnp.prod(jnp.stack([x, jnp.ones_like(x)]), axis=0)


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """Static grid geometry. Hashable, so it can be a static argument of ``jax.jit``."""

    length: float = 7.0  # metres along the heading (2w)
    width: float = 3.5  # metres across it (w)
    cell: float = 0.2  # metres
    x_min: float = 0.0  # where the rectangle starts along the heading (agent at x = 0)

    @property
    def rows(self) -> int:  # H
        return int(round(self.length / self.cell))

    @property
    def cols(self) -> int:  # W
        return int(np.ceil(self.width / self.cell - 1e-9))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def y_min(self) -> float:
        return -0.5 * self.cols * self.cell

    def centres(self):
        """Cell centres in the agent frame: [H, W, 2] (x, y), as a JAX array."""
        xs = self.x_min + (jnp.arange(self.rows) + 0.5) * self.cell
        ys = self.y_min + (jnp.arange(self.cols) + 0.5) * self.cell
        return jnp.stack(jnp.meshgrid(xs, ys, indexing="ij"), axis=-1)

    def cell_of(self, xy):
        """Cell indices of points, clipped into the grid: xy [..., 2] -> (i, j, inside [...])."""
        fi = jnp.floor((xy[..., 0] - self.x_min) / self.cell)
        fj = jnp.floor((xy[..., 1] - self.y_min) / self.cell)
        inside = (fi >= 0) & (fi < self.rows) & (fj >= 0) & (fj < self.cols)
        i = jnp.clip(fi, 0, self.rows - 1).astype(jnp.int32)
        j = jnp.clip(fj, 0, self.cols - 1).astype(jnp.int32)
        return i, j, inside

    def centre_of(self, i, j):
        """Centre (x, y) of cell (i, j): [..., 2]."""
        x = self.x_min + (i + 0.5) * self.cell
        y = self.y_min + (j + 0.5) * self.cell
        return jnp.stack([x, y], axis=-1)
