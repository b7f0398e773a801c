"""The path stage's cost model: the 8-neighbourhood, step lengths and the cell cost transform.

Every other module of ``path/`` (relaxation, walk, shortcut, samples, soft path) prices a step the
same way, so the definitions live here, once (METHOD.md s.5).

Cost transform (``cell_cost``)
------------------------------
The cost of *entering* cell ``b`` is::

    c(w_b) = floor + scale * softplus(-w_b / temperature)      (defaults 0.05, 1.0, 10.0)

and the step from cell ``a`` into its 8-neighbour ``b`` costs ``|a - b| * c(w_b)`` with
``|a - b|`` in metres (``cell`` or ``cell * sqrt(2)``). Why this form:

* smooth, positive and strictly decreasing in ``w`` (``d c / d w = -scale/temperature *
  sigmoid(-w/temperature) < 0``);
* bounded below by ``floor > 0``, so even a path through very likely cells pays for its
  length and the shortest of equally likely paths wins;
* well scaled for the map's range ``w in [-50, 100]``: ``c(-50) ~ 5.05``, ``c(-10) ~ 1.36``,
  ``c(5) ~ 0.52`` (the initial weight), ``c(25) ~ 0.13``, ``c(35) ~ 0.08`` (a first-candidate
  visit), ``c(100) ~ 0.05``; it grows only linearly for very negative weights, so nothing
  overflows, and ``+inf`` (the destination cell) gives exactly ``floor``;
* only ``scale / floor`` changes which path wins (the total cost is homogeneous), so
  ``scale`` is the single array leaf to tune; ``temperature`` and ``floor`` are keywords.

Impassable cells (``passable`` False, weight ``-inf`` or NaN) cost ``+inf``: they cannot be
entered. A path may still *leave* such a cell, but ``walk.greedy_descent`` reports
``reached=False`` when the start cell is impassable (the caller decides what to do).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

# The 8-neighbourhood as (di, dj) offsets; index d is shared by every module of path/.
OFFSETS = np.array(
    [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int32
)  # [8, 2]
STEP_UNITS = np.hypot(OFFSETS[:, 0], OFFSETS[:, 1])  # [8] in cells


def step_lengths(cell: float) -> np.ndarray:
    """Step lengths in metres per direction (host constant, float32). -> [8]"""
    return (cell * STEP_UNITS).astype(np.float32)


DEFAULT_TEMPERATURE = 10.0
DEFAULT_FLOOR = 0.05


def impassable_mask(weights, passable):
    """Cells that cannot be entered. weights [H, W], passable [H, W] bool -> [H, W] bool."""
    return (~passable) | jnp.isneginf(weights) | jnp.isnan(weights)


def cell_cost(
    weights,
    passable,
    scale,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
    blocked: float = float("inf"),
):
    """Per-cell entering cost (per metre). weights [H, W], passable [H, W] bool -> [H, W].

    ``floor + scale * softplus(-w / temperature)``; impassable cells get ``blocked``
    (``+inf`` for the hard path; ``path.soft`` passes a large finite number). ``scale`` is an
    array leaf (``[]``). Weights are clipped to +-1e4 before the transform so ``+-inf`` give
    finite values and finite gradients (``+inf`` -> exactly ``floor``).
    """
    w = jnp.clip(jnp.nan_to_num(weights, nan=0.0), -1e4, 1e4)
    c = floor + scale * jax.nn.softplus(-w / temperature)
    return jnp.where(impassable_mask(weights, passable), blocked, c)


def shift_from(x, di: int, dj: int, fill):
    """``out[i, j] = x[i + di, j + dj]`` (``fill`` outside the grid). x [H, W] -> [H, W]."""
    h, w = x.shape
    padded = jnp.pad(x, 1, constant_values=fill)
    return lax.dynamic_slice(padded, (1 + di, 1 + dj), (h, w))


def neighbour_step_values(dist, cost, cell: float, fill):
    """For every cell a and direction d: ``|d| * cost[a+d] + dist[a+d]``. -> [8, H, W]."""
    lengths = step_lengths(cell)
    out = []
    for d, (di, dj) in enumerate(OFFSETS):
        c_b = shift_from(cost, int(di), int(dj), fill)
        v_b = shift_from(dist, int(di), int(dj), fill)
        out.append(lengths[d] * c_b + v_b)
    return jnp.stack(out)
