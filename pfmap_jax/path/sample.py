"""Stochastic descent: cell paths drawn from the Boltzmann policy of a cost-to-go.

``walk.greedy_descent`` follows the cheapest neighbour down converged distances; ``boltzmann_walk``
draws the neighbour instead. At cell ``a`` with cost-to-go ``dist`` (to ``to_ij``) the step
to its 8-neighbour ``b = a + d`` has the advantage::

    A(a, d) = |d| * cost[b] + dist[b] - dist[a]   (>= 0; 0 for the cheapest neighbour)

and is taken with probability ``exp(-A / tau) / sum_d' exp(-A(a, d') / tau)``: every step
a choice among near-optimal moves, ``tau`` (cost units, > 0) saying how near. As
``tau -> 0`` the walk is the greedy descent (ties aside). The walk stops at
``to_ij`` or after ``n_steps`` steps. Written for ONE grid and ONE walk; vmapped by the
caller (``models.pfmap.sample_one``).

``reversed_cells`` turns a walk from B down to A into the cell path from A to B (the
layout ``walk.cell_vertices`` reads, as (i, j) cells), so that one cost-to-go *to the start* serves paths to
any number of sampled destinations (the walk runs from each destination to the start).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from pfmap_jax.path.cost import OFFSETS, step_lengths

MIN_TAU = 1e-6  # below this the policy is the greedy descent (avoids a division by 0)


class _WalkCarry(NamedTuple):
    buf: jax.Array  # [n_steps + 1, 2] int32
    k: jax.Array  # [] int32  cells written so far
    cur: jax.Array  # [2] int32
    key: jax.Array  # PRNG key


@functools.partial(jax.jit, static_argnames=("cell", "n_steps"))
def boltzmann_walk(dist, cost, from_ij, to_ij, key, tau, *, cell: float = 0.2, n_steps: int = 106):
    """A path drawn from the Boltzmann policy of ``dist`` (cost-to-go to ``to_ij``).

    dist [H, W], cost [H, W] (per metre, ``inf`` impassable), from_ij [2], to_ij [2] int,
    key a PRNG key, tau [] (cost units). Returns (cells [n_steps + 1, 2] int32, length []
    int32, reached [] bool): ``cells[:length]`` from ``from_ij`` to the cell where it stopped,
    entries past ``length`` repeating the last. When ``from_ij`` is impassable or cannot
    reach ``to_ij`` (``dist`` inf), or the walk has not arrived after ``n_steps`` steps,
    ``reached`` is False; in the first two cases the path is ``from_ij`` alone.
    """
    h, w = dist.shape
    from_ij = jnp.asarray(from_ij, jnp.int32)
    to_ij = jnp.asarray(to_ij, jnp.int32)
    ok = jnp.isfinite(dist[from_ij[0], from_ij[1]]) & jnp.isfinite(cost[from_ij[0], from_ij[1]])
    offsets = jnp.asarray(OFFSETS)
    lengths = jnp.asarray(step_lengths(cell))
    inv_tau = 1.0 / jnp.maximum(tau, MIN_TAU)

    def cond(c: _WalkCarry):
        return ok & jnp.any(c.cur != to_ij) & (c.k <= n_steps)

    def body(c: _WalkCarry):
        nbr = c.cur + offsets  # [8, 2]
        inside = (nbr[:, 0] >= 0) & (nbr[:, 0] < h) & (nbr[:, 1] >= 0) & (nbr[:, 1] < w)
        ni, nj = jnp.clip(nbr[:, 0], 0, h - 1), jnp.clip(nbr[:, 1], 0, w - 1)
        q = lengths * cost[ni, nj] + dist[ni, nj]  # [8]
        q = jnp.where(inside & jnp.isfinite(q), q, jnp.inf)
        adv = q - jnp.min(q)  # the advantage up to the constant dist[a] - min q (0 when converged)
        key, sub = jax.random.split(c.key)
        d = jax.random.categorical(sub, jnp.where(jnp.isfinite(adv), -adv * inv_tau, -jnp.inf))
        nxt = nbr[d]
        return _WalkCarry(c.buf.at[c.k].set(nxt), c.k + 1, nxt, key)

    buf0 = jnp.zeros((n_steps + 1, 2), jnp.int32).at[0].set(from_ij)
    out = lax.while_loop(cond, body, _WalkCarry(buf0, jnp.array(1, jnp.int32), from_ij, key))
    reached = ok & jnp.all(out.cur == to_ij)
    length = jnp.where(ok, jnp.minimum(out.k, n_steps + 1), 1)
    last = out.buf[length - 1]
    cells = jnp.where((jnp.arange(n_steps + 1) < length)[:, None], out.buf, last)
    return cells, length, reached


def reversed_cells(cells, length):
    """cells [M, 2] with ``cells[:length]`` a path, later entries repeating the last ->
    the same path backwards, ``out[:length]`` = cells[length-1], ..., cells[0], and the
    entries past ``length`` repeating its last cell (``cells[0]``)."""
    m = cells.shape[0]
    idx = jnp.maximum(length - 1 - jnp.arange(m), 0)
    return cells[idx]
