"""Predicted destination, eq. 14: ``D = sum_i ws_i D_i + wcs D_cs``.

* ``D_i``: end point of candidate future i (agent frame), for the first
  ``cfg.n_candidates`` candidates that ``cand_mask`` marks real.
* ``D_cs``: "the symmetric starting point of the known trajectory" (METHOD reading): the
  observed start reflected through the current position and scaled to the horizon,
  ``x_now + (x_now - x_start) * p / (f - 1)``; in the agent frame (``x_now = 0``) that is
  ``-obs[0] * p / (f - 1)``.
* ``cfg.normalise_destination`` (default): divided by the sum of the weights used
  (masked candidates drop out of both sums), a convex combination. Otherwise the literal
  sum, taken in the agent frame (origin at ``x_now``), i.e. the weighted displacements
  added up (with the paper's weights 1.35 times their mean). If every weight in use is 0
  the normalised form returns ``D_cs``.

Differentiable in ``params.dest_w``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfmap_jax.params import MapConfig, MapParams


def constant_speed_point(obs, p: int, obs_steps=None):
    """D_cs: obs [f, 2] -> [2], the observed displacement continued for p steps.

    ``obs_steps`` [] (optional): real observed steps of a front-padded short track (the
    padding repeats the first position), so the step rate is taken over
    ``obs_steps - 1`` steps instead of ``f - 1``; with fewer than 2 real steps D_cs is the
    current position.
    """
    f = obs.shape[0]
    if f < 2:
        raise ValueError(f"need at least 2 observed steps, got {f}")
    now = obs[-1]
    if obs_steps is None:
        return now + (now - obs[0]) * (p / (f - 1))
    n = jnp.asarray(obs_steps)
    rate = jnp.where(n >= 2, p / jnp.maximum(n - 1, 1).astype(obs.dtype), 0.0)
    return now + (now - obs[0]) * rate


def recent_velocity_point(obs, p: int, m: int, obs_steps=None):
    """``D_cs`` under ``dcs_rule="recent"``: obs [f, 2] -> [2], the mean of the last m
    observed displacements continued for p steps (m clipped to the real observed steps)."""
    f = obs.shape[0]
    m = min(m, f - 1)
    n = jnp.asarray(f if obs_steps is None else obs_steps)
    mm = jnp.clip(n - 1, 0, m)  # real displacements available, at most m
    now = obs[-1]
    back = obs[f - 1 - mm]  # dynamic index: the point mm steps back
    rate = jnp.where(mm > 0, p / jnp.maximum(mm, 1).astype(obs.dtype), 0.0)
    return now + (now - back) * rate


def predict_destination(params: MapParams, cfg: MapConfig, obs, cand, cand_mask, obs_steps=None):
    """Eq. 14. obs [f, 2], cand [k, p', 2], cand_mask [k] bool -> D [2] (agent frame).

    ``obs_steps`` []: optional count of real observed steps (``Batch.obs_steps``).
    """
    n = min(cand.shape[0], cfg.n_candidates)
    ends = cand[:n, -1]  # [n, 2]
    w = params.dest_w[:n] * jnp.asarray(cand_mask[:n], params.dest_w.dtype)  # [n]
    wcs = params.dest_w[-1]
    if cfg.dcs_rule == "recent":
        dcs = recent_velocity_point(obs, cfg.horizon, cfg.dcs_steps, obs_steps)
    else:
        dcs = constant_speed_point(obs, cfg.horizon, obs_steps)
    total = jnp.sum(w[:, None] * ends, axis=0) + wcs * dcs
    if not cfg.normalise_destination:
        return total
    wsum = jnp.sum(w) + wcs
    ok = wsum != 0
    return jnp.where(ok, total / jnp.where(ok, wsum, 1.0), dcs)


def predict_destinations(params: MapParams, cfg: MapConfig, obs, cand, cand_mask, obs_steps=None):
    """Batched eq. 14: obs [B, f, 2], cand [B, k, p, 2], cand_mask [B, k], obs_steps [B] -> [B, 2]."""
    if obs_steps is None:
        return jax.vmap(lambda o, c, m: predict_destination(params, cfg, o, c, m))(obs, cand, cand_mask)
    return jax.vmap(lambda o, c, m, n: predict_destination(params, cfg, o, c, m, n))(
        obs, cand, cand_mask, obs_steps)
