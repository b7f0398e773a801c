"""The differentiable counterpart of ``terminal``: soft relaxation with the goal cost as a
stop action, and the expected positions of the Boltzmann walk (used by ``tune.motion``).

Same finite stand-ins as ``soft`` (``BLOCKED_COST`` per metre for impassable cells,
``UNREACHED`` outside the grid). The soft cost-to-go is a soft-min over nine actions, stop
(the terminal cost ``T``) and the eight moves (with ``soft``'s ``+tau log 8`` per step)::

    V(a) = -tau log( exp(-T(a)/tau) + sum_d exp(-(|d| cost[a+d] + V(a+d) + tau log 8) / tau) )

run for a static ``n_iter`` sweeps from ``V = T``. The Boltzmann policy over the same nine
actions moves an occupancy forward for ``n_steps`` steps; stopped mass stays where it
stopped. ``m_t`` is the expected position after t steps (cell centres in metres, the exact
start for the start cell), the polyline the soft model walks at ``s(t)``. As ``tau -> 0`` the
policy becomes ``terminal.descend`` (tested on real queries in ``tests/tune/test_motion_tune.py``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.path.cost import OFFSETS, neighbour_step_values, shift_from
from pfmap_jax.path.soft import LOG8, UNREACHED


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
