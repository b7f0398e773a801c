"""Registration of the built-in methods (each import registers its methods)."""
from __future__ import annotations

import jax.numpy as jnp

from . import baselines
from .methods import Context, local_predictor, register


@register("cvm", "constant velocity: the last observed displacement repeated")
def _cvm(ctx: Context):
    p = ctx.window.pred_len
    return local_predictor(lambda b: baselines.constant_velocity(jnp.asarray(b.obs, jnp.float32), p=p))


@register("linear", "least-squares line through the observed points, extrapolated")
def _linear(ctx: Context):
    p = ctx.window.pred_len
    return local_predictor(lambda b: baselines.linear(jnp.asarray(b.obs, jnp.float32), p=p))
