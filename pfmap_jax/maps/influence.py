"""Influence ``Imp(m, n, t)`` of a neighbour n on the central agent m (eqs. 1-2).

    n in front of m:  Imp = exp(-0.5 d^2 / (2/v)) * exp(-0.5 d^2 / v)
    n behind m:       Imp = exp(-0.5 d^2 / (2/v)) * exp(-0.5 d^2 / (1/(2v)))

Readings:

* ``v`` is the central agent's speed at step t in **metres per second** (step length /
  ``dt``), as in Lerner et al.'s pedestrian model that the paper cites. In m/s the
  front lobe is the wider one for any walking speed above 1/sqrt(2) = 0.71 m/s
  (front variance v, behind 1/(2v)); in metres per step (about 0.5) it would be the other
  way round, which contradicts "in front matters more".
* The speed and heading at step t come from the displacement into step t
  (``obs[t] - obs[t-1]``; step 0 uses the first displacement). A zero displacement takes
  the agent frame's heading (+x).
* "In front" means a strictly positive projection of ``nbr - obs`` on that heading;
  side by side (projection 0) uses the behind rule.
* ``v -> 0``: the common factor is ``exp(-0.25 v d^2)`` and the behind factor
  ``exp(-v d^2)`` (no division); only the front factor divides by ``v``, floored at
  ``v_floor`` (1e-3 m/s), which is its limit (0 for d > 0, 1 at d = 0) to float precision.
  Imp is in (0, 1], equal to 1 at d = 0.
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.grid import materialise


def imp(d, in_front, v, *, v_floor: float = 1e-3):
    """Eqs. 1-2. d [...] metres, in_front [...] bool, v [...] m/s (broadcast) -> [...]."""
    d2 = d * d
    common = jnp.exp(-0.25 * v * d2)  # exp(-0.5 d^2 / (2/v))
    front = jnp.exp(-0.5 * d2 / jnp.maximum(v, v_floor))  # exp(-0.5 d^2 / v)
    behind = jnp.exp(-v * d2)  # exp(-0.5 d^2 / (1/(2v)))
    return common * jnp.where(in_front, front, behind)


def central_motion(obs, *, dt: float = 0.4):
    """Speed [f] (m/s) and unit heading [f, 2] of the central agent at each observed step."""
    if obs.shape[0] < 2:
        raise ValueError(f"need at least 2 observed steps, got {obs.shape[0]}")
    disp = obs[1:] - obs[:-1]  # [f-1, 2]
    disp = jnp.concatenate([disp[:1], disp], axis=0)  # [f, 2]
    sq = jnp.sum(disp * disp, axis=-1)
    moving = sq > 1e-18
    step = jnp.where(moving, jnp.sqrt(jnp.where(moving, sq, 1.0)), 0.0)  # [f]
    heading = jnp.where(
        moving[:, None], disp / jnp.where(moving, step, 1.0)[:, None], jnp.array([1.0, 0.0], obs.dtype)
    )
    return step / dt, heading


def neighbour_influence(obs, nbr, nbr_mask, *, dt: float = 0.4, v_floor: float = 1e-3, step: int | None = None):
    """Imp(m, n, t) for every neighbour and observed step of one agent.

    obs [f, 2] central track, nbr [K, f, 2], nbr_mask [K, f] -> [K, f] (0 where masked);
    with ``step`` (an observed step, e.g. -1) only that step: -> [K], the same values as
    ``[:, step]`` of the whole (the same arithmetic on the sliced inputs; the descriptors
    need the last step alone, and XLA does not slice the exponentials through).
    All positions in one frame (the agent frame). Use ``jax.vmap`` for a batch.

    The sums over the trailing axis of 2 (``|rel|^2`` and the projection on the heading) add
    two separately rounded, materialised products: no FMA can form whatever XLA fuses them
    into, and XLA:CPU runs them in the elementwise kernel instead of two library reductions.
    """
    speed, heading = central_motion(obs, dt=dt)  # [f], [f, 2]
    if step is not None:
        speed, heading, obs, nbr, nbr_mask = speed[step], heading[step], obs[step], nbr[:, step], nbr_mask[:, step]
    rel = nbr - obs[None]  # [K, f, 2] ([K, 2] at one step)
    p = materialise(jnp.stack([rel * rel, rel * heading[None]]))  # [2, K, f, 2] rounded products
    sq = p[0, ..., 0] + p[0, ..., 1]
    d = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)  # [K, f]
    in_front = p[1, ..., 0] + p[1, ..., 1] > 0  # [K, f]
    return jnp.where(nbr_mask, imp(d, in_front, speed[None], v_floor=v_floor), 0.0)
