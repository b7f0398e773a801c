"""Differentiable relaxation of the shortest-path stage (for gradient-based tuning).

Same grid, cell cost and step cost as the hard path (``path.cost``, see its docstring), with
three changes that make the whole map -> trajectory computation differentiable:

1. **Finite stand-ins for inf.** Impassable cells cost ``BLOCKED_COST`` per metre and
   "not reached yet" / outside the grid is ``UNREACHED``; with ``exp(-x / tau)`` these
   weigh exactly 0 for any sensible ``tau``, and no ``inf - inf`` can make a NaN gradient.
   The price: a target the hard path cannot reach is reached *through* obstacles, and the
   returned ``value`` (``>= cell * BLOCKED_COST``) is how a caller tells (the hard
   ``reached`` flag is the authority).
2. **Soft Bellman-Ford** with temperature ``tau``::

       V[a] = -tau * log( (1/8) * sum_d exp(-(|d| * cost[a+d] + V[a+d]) / tau) ),  V[target] = 0

   a soft-min over the 8 neighbours. The ``1/8`` (i.e. ``+tau*log 8`` per step) is our choice:
   without it the sum over the exponentially many cyclic walks makes ``V`` run off to
   ``-inf`` once ``tau`` exceeds about ``min step cost / log 8`` (~ 0.005 here); with it
   every step weighs ``< 1/8`` and ``V`` stays bounded, between the hard distance and the
   hard distance ``+ tau * log 8`` per sweep. It vanishes as ``tau -> 0``. The loop runs a
   static ``n_iter`` sweeps (default ``2 * (H + W) = 106``): enough for any path of that
   many steps; cells whose cheapest path needs more steps keep an ``UNREACHED``-sized value.
   The offset acts as a per-step length penalty ``tau * log 8``, so keep ``tau`` small against
   the step costs (about 0.01 .. 0.3 with the default cost transform): default 0.01.
3. **Expected walk.** The Boltzmann policy ``pi(d | a) ~ exp(-(|d| cost[a+d] + V[a+d]) / tau)``
   (the target absorbs) moves an occupancy distribution from the start cell for a static
   ``n_steps`` (default ``2 * (H + W)``). ``m_t`` is the expected position after ``t`` steps,
   using the cell centres except the exact ``start_xy`` for the start cell and ``end_xy``
   for the target cell. The polyline ``start_xy, m_1 .. m_T, end_xy`` is resampled at
   uniform arc length into ``p`` points (``walk.resample_polyline``).

As ``tau -> 0`` the policy becomes the greedy descent of ``walk.greedy_descent``, ``m_t`` the
hard path's polyline vertices, and the prediction the hard ``walk.batch_paths`` (tested).

``soft_relax_from`` and ``soft_rollout`` are the same with the goal cost as a stop action,
the differentiable counterpart of ``relax.relax_from`` and ``walk.stopping_descent`` (used
by ``tune.motion``).

Shapes: weights, passable, cost [H, W] (one agent; vmapped by the caller), start_xy,
target_xy [2], tau [] and scale [] arrays; trajectories [p, 2].
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pfmap_jax.grid import GridConfig
from pfmap_jax.path.cost import (
    DEFAULT_FLOOR,
    DEFAULT_TEMPERATURE,
    OFFSETS,
    cell_cost,
    neighbour_step_values,
    shift_from,
)
from pfmap_jax.path.walk import resample_polyline

BLOCKED_COST = 1e4  # per metre, entering an impassable cell
UNREACHED = 1e6  # initial cost-to-go, and the value outside the grid
DEFAULT_TAU = 0.01  # small against the default step costs (about 0.01 .. 0.3)
LOG8 = float(np.log(8.0))


class SoftPathResult(NamedTuple):
    """Output of ``soft_path_predict`` (leading ``[B]`` when batched)."""

    traj: jax.Array  # [p, 2] differentiable predicted positions, agent frame
    value: jax.Array  # [] soft cost-to-go at the start cell
    arrived: jax.Array  # [] probability mass absorbed at the target after n_steps


def default_steps(grid: GridConfig) -> int:
    """Static sweep / step count used when none is given: ``2 * (H + W)``."""
    return 2 * (grid.rows + grid.cols)


def _is_cell(shape, ij):
    i = jnp.arange(shape[0])[:, None]
    j = jnp.arange(shape[1])[None, :]
    return (i == ij[0]) & (j == ij[1])  # [H, W]


def soft_distance_to_target(cost, target_ij, tau, *, cell: float = 0.2, n_iter: int):
    """Soft cost-to-go after ``n_iter`` sweeps. cost [H, W] finite, target_ij [2], tau [] -> [H, W]."""
    is_t = _is_cell(cost.shape, target_ij)
    v0 = jnp.where(is_t, 0.0, UNREACHED).astype(cost.dtype)

    def sweep(v, _):
        vals = neighbour_step_values(v, cost, cell, UNREACHED)  # [8, H, W]
        new = -tau * (jax.nn.logsumexp(-vals / tau, axis=0) - LOG8)
        return jnp.where(is_t, 0.0, new), None

    v, _ = lax.scan(sweep, v0, None, length=n_iter)
    return v


def soft_policy(dist, cost, target_ij, tau, *, cell: float = 0.2):
    """Boltzmann successor probabilities. -> [8, H, W] over ``OFFSETS``; zero at the target."""
    vals = neighbour_step_values(dist, cost, cell, UNREACHED)  # [8, H, W]
    pi = jax.nn.softmax(-vals / tau, axis=0)
    return jnp.where(_is_cell(cost.shape, target_ij)[None], 0.0, pi)


def expected_positions(policy, points, start_ij, target_ij, n_steps: int):
    """Expected position after 1..n_steps steps of the policy from the start cell.

    policy [8, H, W], points [H, W, 2] position attributed to each cell. Returns
    (m [n_steps, 2], arrived [] mass at the target after the last step).
    """
    shape = policy.shape[1:]
    is_t = _is_cell(shape, target_ij)
    q0 = _is_cell(shape, start_ij).astype(policy.dtype)

    def step(q, _):
        moved = q[None] * policy  # [8, H, W] mass leaving a in direction d
        # Mass from a lands on a + d: out[b] = moved_d[b - d].
        new = sum(
            shift_from(moved[d], -int(di), -int(dj), 0.0) for d, (di, dj) in enumerate(OFFSETS)
        )
        new = new + jnp.where(is_t, q, 0.0)  # the target absorbs
        mass = jnp.maximum(new.sum(), 1e-30)
        m = jnp.einsum("hw,hwc->c", new, points) / mass
        return new, m

    q, m = lax.scan(step, q0, None, length=n_steps)
    return m, jnp.sum(jnp.where(is_t, q, 0.0))


@functools.partial(
    jax.jit, static_argnames=("grid", "p", "temperature", "floor", "n_iter", "n_steps")
)
def soft_path_predict(
    weights,
    passable,
    start_xy,
    target_xy,
    grid: GridConfig,
    p: int,
    scale=1.0,
    tau=DEFAULT_TAU,
    *,
    temperature: float = DEFAULT_TEMPERATURE,
    floor: float = DEFAULT_FLOOR,
    n_iter: int | None = None,
    n_steps: int | None = None,
) -> SoftPathResult:
    """Differentiable counterpart of ``solve.shortest_path_predict`` for one agent.

    weights [H, W] (may hold -inf / +inf), passable [H, W] bool, start_xy [2], target_xy [2],
    scale [] and tau [] arrays (differentiable). ``n_iter`` / ``n_steps`` default to
    ``2 * (H + W)``. Returns ``SoftPathResult(traj [p, 2], value [], arrived [])``; gradients
    with respect to ``weights`` (finite entries), ``scale`` and ``tau`` are finite.
    """
    n_iter = default_steps(grid) if n_iter is None else n_iter
    n_steps = default_steps(grid) if n_steps is None else n_steps
    dtype = jnp.result_type(float)
    start_xy = jnp.asarray(start_xy, dtype)
    target_xy = jnp.asarray(target_xy, dtype)
    cost = cell_cost(
        weights, passable, scale, temperature=temperature, floor=floor, blocked=BLOCKED_COST
    ).astype(dtype)
    si, sj, _ = grid.cell_of(start_xy)
    ti, tj, _ = grid.cell_of(target_xy)
    start_ij, target_ij = jnp.stack([si, sj]), jnp.stack([ti, tj])

    v = soft_distance_to_target(cost, target_ij, tau, cell=grid.cell, n_iter=n_iter)
    pi = soft_policy(v, cost, target_ij, tau, cell=grid.cell)
    points = grid.centres().astype(dtype)  # [H, W, 2]
    points = jnp.where(_is_cell(cost.shape, start_ij)[..., None], start_xy, points)
    points = jnp.where(_is_cell(cost.shape, target_ij)[..., None], target_xy, points)
    m, arrived = expected_positions(pi, points, start_ij, target_ij, n_steps)
    verts = jnp.concatenate([start_xy[None], m, target_xy[None]])  # [n_steps + 2, 2]
    traj = resample_polyline(verts, p)
    return SoftPathResult(traj, v[start_ij[0], start_ij[1]], arrived)


# ----------------------------------------------------------------------------- with a stop action
#
# The differentiable counterpart of ``relax.relax_from``: soft relaxation with the goal cost as a
# stop action, and the expected positions of the Boltzmann walk (used by ``tune.motion``).
#
# Same finite stand-ins as above (``BLOCKED_COST`` per metre for impassable cells,
# ``UNREACHED`` outside the grid). The soft cost-to-go is a soft-min over nine actions, stop
# (the terminal cost ``T``) and the eight moves (with the ``+tau log 8`` per step above)::
#
#     V(a) = -tau log( exp(-T(a)/tau) + sum_d exp(-(|d| cost[a+d] + V(a+d) + tau log 8) / tau) )
#
# run for a static ``n_iter`` sweeps from ``V = T``. The Boltzmann policy over the same nine
# actions moves an occupancy forward for ``n_steps`` steps; stopped mass stays where it
# stopped. ``m_t`` is the expected position after t steps (cell centres in metres, the exact
# start for the start cell), the polyline the soft model walks at ``s(t)``. As ``tau -> 0`` the
# policy becomes ``walk.stopping_descent`` (tested on real queries in ``tests/tune/test_motion_tune.py``).


def soft_relax_from(cost, init, tau, *, cell: float = 0.2, n_iter: int = 64):
    """Soft cost-to-go with a stop action. cost [H, W] finite (``BLOCKED_COST`` for walls),
    init [H, W] finite (``UNREACHED`` where one cannot stop), tau [] -> V [H, W]."""

    def sweep(v, _):
        vals = neighbour_step_values(v, cost, cell, UNREACHED) + tau * LOG8  # [8, H, W]
        allv = jnp.concatenate([init[None], vals], 0)  # [9, H, W]
        return -tau * jax.nn.logsumexp(-allv / tau, axis=0), None

    return lax.scan(sweep, init, None, length=n_iter)[0]


def soft_rollout(value, cost, init, tau, start_ij, points, *, cell: float = 0.2, n_steps: int = 64):
    """Expected positions of the Boltzmann walk (stop or move) after 1..n_steps steps.

    value, cost, init [H, W]; start_ij [2]; points [H, W, 2] the position of each cell
    (metres). Returns (m [n_steps, 2], stopped [] mass that chose to stop by the end)."""
    vals = neighbour_step_values(value, cost, cell, UNREACHED) + tau * LOG8  # [8, H, W]
    pi = jax.nn.softmax(-jnp.concatenate([init[None], vals], 0) / tau, axis=0)  # [9, H, W]
    h, w = value.shape
    q0 = ((jnp.arange(h)[:, None] == start_ij[0]) & (jnp.arange(w)[None, :] == start_ij[1])).astype(value.dtype)

    def step(carry, _):
        q, stopped = carry  # moving mass, stopped mass [H, W]
        moved = q[None] * pi[1:]
        new = sum(shift_from(moved[d], -int(di), -int(dj), 0.0) for d, (di, dj) in enumerate(OFFSETS))
        stopped = stopped + q * pi[0]
        tot = new + stopped
        m = jnp.einsum("hw,hwc->c", tot, points) / jnp.maximum(tot.sum(), 1e-30)
        return (new, stopped), m

    (_, stopped), m = lax.scan(step, (q0, jnp.zeros_like(q0)), None, length=n_steps)
    return m, stopped.sum()
