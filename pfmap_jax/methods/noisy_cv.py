"""The noisy constant-velocity sampler: the honest baseline of sampled metrics.

Sample j starts at the last observed position with the last observed displacement ``v`` and
perturbs its heading and log-speed: ``constant``, one offset each per sample (a fan of
straight lines, speeds log-normal around ``|v|``); ``walk``, random walks (std ``sigma
sqrt(t)``). Normals come from the row's key; zero sigmas give ``cvm``. ``CVM_NOISE``: chosen
per scene on the validation KDE NLL of 20 samples (never min-ADE), and once on every
validation file for ``pfmap predict``."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError, check_choice

VARIANTS = ("constant", "walk")

# Chosen by experiments/calibrate_samplers.py on the validation KDE NLL of 20 samples at
# p = 12 (results/calibration.md, results/calibration.csv; tests/methods/test_samplers.py checks
# this table against the csv). scene -> (variant, sigma_heading [rad], sigma_speed [log]);
# None: all validation files together, for ``pfmap predict``.
CVM_NOISE = {
    "eth": ("walk", 0.15, 0.3),
    "hotel": ("walk", 0.15, 0.3),
    "univ": ("walk", 0.15, 0.3),
    "zara1": ("walk", 0.15, 0.3),
    "zara2": ("walk", 0.15, 0.3),
    None: ("walk", 0.15, 0.3),
}


@cached_jit(static_argnames=("k", "p", "walk"))
def noisy_constant_velocity(obs, keys, sigma_heading, sigma_speed, *, k: int, p: int, walk: bool):
    """k noisy constant-velocity futures: obs [B, f, 2] (f >= 2), keys [B], sigma_heading []
    radians, sigma_speed [] log-speed -> [B, k, p, 2] in obs's frame."""

    def one(o, key):
        v = o[-1] - o[-2]  # [2]
        speed = jnp.sqrt(jnp.sum(v * v))
        heading = jnp.arctan2(v[1], v[0])
        e = jax.random.normal(key, (2, k, p), o.dtype)
        if walk:
            dh, ds = jnp.cumsum(e[0], axis=-1), jnp.cumsum(e[1], axis=-1)  # [k, p]
        else:
            dh, ds = jnp.broadcast_to(e[0, :, :1], (k, p)), jnp.broadcast_to(e[1, :, :1], (k, p))
        th = heading + sigma_heading * dh
        sp = speed * jnp.exp(sigma_speed * ds)
        step = jnp.stack([sp * jnp.cos(th), sp * jnp.sin(th)], axis=-1)  # [k, p, 2]
        return o[-1] + jnp.cumsum(step, axis=1)

    return jax.vmap(one)(obs, keys)


def cvm_noise(scene: str | None, options: dict) -> tuple[str, float, float]:
    """(variant, sigma_heading, sigma_speed): ``CVM_NOISE[scene]`` (None for a scene the
    table does not know), overridden by the options ``noise``, ``sigma_heading``, ``sigma_speed``."""
    variant, sh, ss = CVM_NOISE.get(scene, CVM_NOISE[None])
    variant = str(options.get("noise", variant))
    check_choice("noise", variant, VARIANTS)
    try:
        sh = float(options.get("sigma_heading", sh))
        ss = float(options.get("sigma_speed", ss))
    except ValueError as err:
        raise DataError(f"cvm sampler: {err}") from None
    if not (sh >= 0 and ss >= 0) or sh == float("inf") or ss == float("inf"):
        raise DataError(f"cvm sampler: sigma_heading and sigma_speed must be finite and >= 0, got {sh}, {ss}")
    return variant, sh, ss
