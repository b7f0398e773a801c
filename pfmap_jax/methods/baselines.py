"""Constant-velocity and Linear baselines: the jitted, batched agent-frame kernels and
their method factories (``cvm``, ``linear``)."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pfmap_jax.methods.base import Context, Predictor, local_predictor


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


def make_cvm(ctx: Context) -> Predictor:
    """``cvm``: the last observed displacement repeated."""
    p = ctx.window.pred_len
    return local_predictor(lambda b: constant_velocity(jnp.asarray(b.obs, jnp.float32), p=p), context=False)


def make_linear(ctx: Context) -> Predictor:
    """``linear``: the least-squares line through the observed points, extrapolated."""
    p = ctx.window.pred_len
    return local_predictor(lambda b: linear(jnp.asarray(b.obs, jnp.float32), p=p), context=False)
