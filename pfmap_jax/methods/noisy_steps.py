"""A sampler for any deterministic trajectory model: noisy steps around its own prediction.

The model's prediction ``mean`` [p, 2] (agent frame) is a sequence of steps
``m_t = mean[t] - mean[t-1]`` from the last observed position ``mean[-1] := obs[-1]``.
Sample j walks the same steps with the noisy-CV rule (``methods.noisy_cv``) applied to each
of them instead of to the last observed velocity::

    step_t = exp(sigma_speed * b_t) * R(sigma_heading * a_t) m_t,   x_t = obs[-1] + step_1 + .. + step_t

``constant``  one heading offset ``a`` and one log-speed offset ``b`` per sample (standard
              normals), held over the horizon: the prediction turned and stretched as a whole;
``walk``      ``a_t``, ``b_t`` are random walks (sums of t standard normals, std ``sqrt(t)``):
              the samples curve away from the prediction and change pace along it.

With both sigmas 0 every sample is the prediction; with a straight constant-velocity mean
the samples are exactly ``noisy_cv``'s. A step of length 0 (the model stops the agent) stays
0 in every sample: an agent predicted to stand still gets k equal samples, and the KDE uses
its documented jitter (``harness.distribution``). The normals come from the row's key only
(``methods.base.row_keys``), so a row draws the same samples in any batch.

``step_sampler(local, noise)`` turns a ``LocalFn`` (``batch -> (agent-frame prediction
[B, p, 2], diagnostics)``) into a ``SampleFn`` (``methods.base``): the prediction is
``local``'s, untouched, and the samples are drawn around it. It reads only what ``local``
returns and the observed track (never ``batch.fut`` or ``batch.nbr_fut``).

``STEP_NOISE``: the (variant, sigma_heading, sigma_speed) chosen per method and leave-one-out
scene on the validation KDE NLL of 20 samples at p = 12 (experiments/calibrate_samplers.py,
results/calibration.csv; tests/methods/test_samplers.py checks the table against the csv).
"""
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
    """k noisy versions of each prediction, step by step.

    mean [B, p, 2] the predicted positions, start [B, 2] the last observed positions (same
    frame), keys [B] typed PRNG keys, sigma_heading [] radians, sigma_speed [] log-speed
    -> [B, k, p, 2] in that frame.
    """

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
    """A ``SampleFn`` drawing noisy steps around ``local``'s predictions.

    local: ``batch -> (agent-frame prediction [B, p, 2], diagnostics or None)``; noise:
    (variant ``constant`` | ``walk``, sigma_heading, sigma_speed), e.g. ``step_noise(...)``.
    The sampler returns (``local``'s prediction, its diagnostics, samples [B, k, p, 2]).
    """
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
