"""Constant-velocity and Linear baselines (``cvm``, ``linear``): jitted agent-frame kernels and
their factories. ``cvm`` samples (``noisy_cv``); ``linear`` is deterministic."""
from __future__ import annotations

import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.methods.base import Context, Predictor, local_predictor
from pfmap_jax.methods.noisy_cv import cvm_noise, noisy_constant_velocity
from pfmap_jax.methods.options import resolve


@cached_jit(static_argnames="p")
def constant_velocity(obs, *, p: int):
    """Last observed displacement repeated. obs [B, f, 2] -> [B, p, 2]."""
    vel = obs[:, -1] - obs[:, -2]  # [B, 2]
    steps = jnp.arange(1, p + 1, dtype=obs.dtype)
    return obs[:, -1:, :] + vel[:, None, :] * steps[None, :, None]


@cached_jit(static_argnames="p")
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
    """``cvm``: the last observed displacement repeated; samples from the noisy
    constant-velocity sampler of ``ctx.scene`` (options ``noise``, ``sigma_heading``,
    ``sigma_speed`` override the calibrated ``noisy_cv.CVM_NOISE``)."""
    p = ctx.window.pred_len
    set_ = {k: v for k, v in resolve("cvm", ctx.options).items() if v is not None}
    variant, sh, ss = cvm_noise(ctx.scene, set_)

    def det(b):
        return constant_velocity(jnp.asarray(b.obs, jnp.float32), p=p)

    def sampler(b, k, keys):
        obs = jnp.asarray(b.obs, jnp.float32)
        drawn = noisy_constant_velocity(obs, keys, jnp.float32(sh), jnp.float32(ss), k=k, p=p,
                                        walk=variant == "walk")
        return det(b), None, drawn

    note = f"noisy constant velocity ({variant}: sigma_heading {sh:g} rad, sigma_speed {ss:g} log-speed)"
    return local_predictor(det, sampler, note, context=False)


def make_linear(ctx: Context) -> Predictor:
    """``linear``: the least-squares line through the observed points, extrapolated (no sampler)."""
    p = ctx.window.pred_len
    resolve("linear", ctx.options)  # linear reads no option: any is a one-line error
    return local_predictor(lambda b: linear(jnp.asarray(b.obs, jnp.float32), p=p),
                           sampler_note="deterministic least-squares line, no sampler", context=False)
