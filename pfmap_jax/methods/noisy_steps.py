"""A sampler for any deterministic trajectory model: noisy steps around its own prediction.

The prediction's steps ``m_t = mean[t] - mean[t-1]`` (from ``obs[-1]``) are walked with the
noisy-CV rule (``noisy_cv``) applied to each::

    step_t = exp(sigma_speed * b_t) * R(sigma_heading * a_t) m_t,   x_t = obs[-1] + step_1 + .. + step_t

``constant``: one offset ``a``, ``b`` per sample; ``walk``: random walks (std ``sqrt(t)``).
Zero sigmas give the prediction; a zero step stays zero (the KDE adds its jitter). Normals
come from the row's key. ``step_sampler(local, noise)`` turns a ``LocalFn`` into a
``SampleFn`` whose prediction is ``local``'s, untouched. ``STEP_NOISE``: chosen per scene on
the validation KDE NLL (experiments/calibrate_samplers.py, results/calibration.csv)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.methods.base import LocalFn, SampleFn
from pfmap_jax.methods.noisy_cv import VARIANTS

# method -> scene -> (variant, sigma_heading [rad], sigma_speed [log]); None: every validation file.
# The "pfmap_plus" rows: calibrated around pfmap_plus's prediction jointly with the mixture weight
# of methods/mixture.py (methods/plus.py plugs the mixture in) by
# `experiments/calibrate_samplers.py --methods pfmap_plus`.
STEP_NOISE = {
    "pfmap_plus": {
        "eth": ("walk", 0.45, 0.15),
        "hotel": ("walk", 0.2, 0.2),
        "univ": ("walk", 0.15, 0.1),
        "zara1": ("walk", 0.2, 0.2),
        "zara2": ("walk", 0.45, 0.2),
        None: ("walk", 0.45, 0.2),
    },
}


@cached_jit(static_argnames=("k", "walk"))
def noisy_steps(mean, start, keys, sigma_heading, sigma_speed, *, k: int, walk: bool):
    """k noisy versions of each prediction: mean [B, p, 2], start [B, 2] (last observed position),
    keys [B], sigma_heading [] radians, sigma_speed [] log-speed -> [B, k, p, 2], same frame."""

    def one(m, s, key):
        p = m.shape[0]
        steps = jnp.diff(jnp.concatenate([s[None], m]), axis=0)  # [p, 2] the model's own steps
        e = jax.random.normal(key, (2, k, p), m.dtype)
        if walk:
            a, b = jnp.cumsum(e[0], axis=-1), jnp.cumsum(e[1], axis=-1)  # [k, p]
        else:
            a, b = jnp.broadcast_to(e[0, :, :1], (k, p)), jnp.broadcast_to(e[1, :, :1], (k, p))
        th, scale = sigma_heading * a, jnp.exp(sigma_speed * b)  # [k, p]
        c, sn = jnp.cos(th), jnp.sin(th)
        x = scale * (c * steps[:, 0] - sn * steps[:, 1])
        y = scale * (sn * steps[:, 0] + c * steps[:, 1])
        return s + jnp.cumsum(jnp.stack([x, y], axis=-1), axis=1)  # [k, p, 2]

    return jax.vmap(one)(mean, start, keys)


def step_noise(method: str, scene: str | None, options: dict) -> tuple[str, float, float]:
    """(variant, sigma_heading, sigma_speed): ``STEP_NOISE[method][scene]`` (None for a scene
    the table does not know), overridden by the options ``noise``, ``sigma_heading``, ``sigma_speed``."""
    table = STEP_NOISE[method]
    variant, sh, ss = table.get(scene, table[None])
    opts = {k: v for k, v in options.items() if v is not None}
    variant = str(opts.get("noise", variant))
    check_choice("noise", variant, VARIANTS)
    try:
        sh, ss = float(opts.get("sigma_heading", sh)), float(opts.get("sigma_speed", ss))
    except ValueError as err:
        raise DataError(f"step sampler: {err}") from None
    if not (0 <= sh < float("inf") and 0 <= ss < float("inf")):
        raise DataError(f"step sampler: sigma_heading and sigma_speed must be finite and >= 0, got {sh}, {ss}")
    return variant, sh, ss


def step_sampler(local: LocalFn, noise: tuple[str, float, float]) -> SampleFn:
    """A ``SampleFn`` drawing noisy steps around ``local``'s predictions; noise: (variant
    ``constant`` | ``walk``, sigma_heading, sigma_speed)."""
    variant, sh, ss = noise
    check_choice("noise", variant, VARIANTS)
    if not (0 <= sh < float("inf") and 0 <= ss < float("inf")):
        raise DataError(f"step sampler: sigma_heading and sigma_speed must be finite and >= 0, got {sh}, {ss}")

    def sampler(batch, k, keys):
        pred, diag = local(batch)
        pred = np.asarray(pred)
        smp = noisy_steps(jnp.asarray(pred, jnp.float32), jnp.asarray(batch.obs[:, -1], jnp.float32), keys,
                          jnp.float32(sh), jnp.float32(ss), k=int(k), walk=variant == "walk")
        return pred, diag, np.asarray(smp, np.float64)

    return sampler


def step_note(noise: tuple[str, float, float]) -> str:
    """The one-line ``sampler_note`` of a step sampler."""
    variant, sh, ss = noise
    return (f"noisy steps around the prediction ({variant}: sigma_heading {sh:g} rad, sigma_speed {ss:g})")
