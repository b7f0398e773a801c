"""The speed model of ``pfmap_plus``: velocity, heading and the distance walked after each step.

Measured on the validation splits (``results/motion_selection.md``; the research behind each
choice is summarised in ``results/motion.md``):

* **Velocity** = the last observed displacement (the SGAN tracks are smooth: every average
  over more steps, weighted or adapted to straightness, predicted worse). With the group
  term it is blended with the last displacements of *co-moving* neighbours
  (``blended_velocity``), the one neighbour signal that paid.
* **Heading** = the direction of that velocity (persistence; continuing the turn rate,
  even damped, predicted worse). A standing agent takes +x (its frame's heading).
* **Speed profile** over the horizon, for step ``j = 1..p``::

      u_j = |v| * r**kappa * max(1 - decel * j, 0)

  with ``r`` the straightness of the last ``m`` observed steps (chord over path length, 1
  for an agent that stood still): curved tracks walk less far, and everybody slows a little.
  ``s(t) = u_1 + .. + u_t`` is the distance walked after t steps.

``decel``, ``kappa`` and the group weights are array arguments (tunable, differentiable);
``p`` and ``m`` are static. No NaN for any finite input, and finite gradients (norms and
powers are guarded).
"""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.grid import safe_norm


def straightness(obs, m: int):
    """Chord over path length of the last m observed steps: obs [f, 2] -> [] in [0, 1]
    (1 when the agent did not move; front padding of a short track counts as standing)."""
    m = min(m, obs.shape[0] - 1)
    seg = obs[-m - 1:]
    path = jnp.sum(safe_norm(seg[1:] - seg[:-1]))
    chord = safe_norm(seg[-1] - seg[0])
    return jnp.where(path > 1e-6, jnp.minimum(chord / jnp.maximum(path, 1e-6), 1.0), 1.0)


def group_weights(obs, nbr, nbr_mask, w, sx, sv):
    """Weights [K] of co-moving neighbours at the last observed step::

        w_n = w * exp(-|x_n - x|^2 / (2 sx^2)) * exp(-(|v_n - v| / max(|v|, 0.05))^2 / (2 sv^2))

    (``sx`` metres, ``sv`` relative to the agent's own speed, so a slow pair and a fast pair
    walking together weigh the same); 0 for a neighbour not seen at the last two steps.
    obs [f, 2], nbr [K, f, 2], nbr_mask [K, f] bool; w, sx, sv [] (sx, sv > 0)."""
    va = obs[-1] - obs[-2]
    seen = nbr_mask[:, -1] & nbr_mask[:, -2]
    vn = nbr[:, -1] - nbr[:, -2]  # [K, 2]
    dx2 = jnp.sum((nbr[:, -1] - obs[-1]) ** 2, -1)
    dv2 = jnp.sum((vn - va) ** 2, -1) / jnp.maximum(jnp.sum(va * va), 0.05**2)
    arg = -0.5 * dx2 / (sx * sx) - 0.5 * dv2 / (sv * sv)
    return jnp.where(seen, w * jnp.exp(jnp.where(seen, arg, 0.0)), 0.0)


def blended_velocity(obs, nbr, nbr_mask, w, sx, sv):
    """The agent's last displacement blended with its co-moving neighbours':
    ``(v_a + sum_n w_n v_n) / (1 + sum_n w_n)`` -> [2] metres per step (``group_weights``)."""
    g = group_weights(obs, nbr, nbr_mask, w, sx, sv)  # [K]
    seen = nbr_mask[:, -1] & nbr_mask[:, -2]
    vn = jnp.where(seen[:, None], nbr[:, -1] - nbr[:, -2], 0.0)
    return (obs[-1] - obs[-2] + jnp.sum(g[:, None] * vn, 0)) / (1.0 + jnp.sum(g))


def speed_profile(speed, r, decel, kappa, p: int):
    """Speed of each predicted step ``u_j = speed * r**kappa * max(1 - decel j, 0)`` -> [p]."""
    rk = jnp.where(r > 0, jnp.exp(kappa * jnp.log(jnp.maximum(r, 1e-6))), 0.0)
    j = jnp.arange(1, p + 1, dtype=jnp.result_type(speed))
    return speed * rk * jnp.maximum(1.0 - decel * j, 0.0)


def kinematic_profile(obs, v, decel, kappa, *, p: int, m: int = 7):
    """obs [f, 2], velocity v [2] (e.g. ``blended_velocity``), decel, kappa [] ->
    (s [p] distance walked after each step, heading [2] unit vector)."""
    speed = safe_norm(v)
    head = jnp.where(speed > 1e-9, v / jnp.maximum(speed, 1e-9), jnp.array([1.0, 0.0], obs.dtype))
    u = speed_profile(speed, straightness(obs, m), decel, kappa, p)
    return jnp.cumsum(u), head
