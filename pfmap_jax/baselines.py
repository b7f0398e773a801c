"""Constant-velocity and Linear baselines, in the agent frame, jitted and batched."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


@functools.partial(jax.jit, static_argnames="p")
def constant_velocity(obs, *, p: int):
    """Last observed displacement repeated. obs [B, f, 2] -> [B, p, 2]."""
    vel = obs[:, -1] - obs[:, -2]  # [B, 2]
    steps = jnp.arange(1, p + 1, dtype=obs.dtype)
    return obs[:, -1:, :] + vel[:, None, :] * steps[None, :, None]


@functools.partial(jax.jit, static_argnames="p")
def linear(obs, *, p: int):
    """Least-squares line x(t) = a + b t (each coordinate) through the f observed points,
    extrapolated to t = f .. f + p - 1. obs [B, f, 2] -> [B, p, 2]."""
    f = obs.shape[1]
    t = jnp.arange(f, dtype=obs.dtype)
    tm = t.mean()
    xm = obs.mean(axis=1)  # [B, 2]
    slope = jnp.einsum("t,btc->bc", t - tm, obs - xm[:, None]) / jnp.sum((t - tm) ** 2)
    tf = jnp.arange(f, f + p, dtype=obs.dtype)
    return xm[:, None] + slope[:, None] * (tf - tm)[None, :, None]
