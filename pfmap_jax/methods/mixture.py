"""pfmap_plus's sampler: the matched candidates' futures mixed with noisy steps around the prediction.

Noisy steps alone lost the validation KDE NLL to noisy CV although the prediction is better
(``results/calibration.md``): a cloud around one mean cannot cover the futures it does not
predict (a turn, a stop), and the matched candidates are such alternatives. Of the K samples
of an agent, slots 0 .. m-1 (``m = floor(mix * K + 1/2)``) are the top-m matched futures in
residual form (``candidates(..., residual=True)``; a missing match takes step sample j) and
slots m .. K-1 the noisy steps (the same draws as without the mixture); ``mix = 0`` is the
noisy-steps sampler exactly. ``MIX``: chosen per scene with the step noise on the validation
KDE NLL (``experiments/calibrate_samplers.py``), never on min-ADE or a test split."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError
from pfmap_jax.methods.base import LocalFn, SampleFn
from pfmap_jax.methods.noisy_steps import step_note, step_sampler

# method -> scene -> fraction of the K samples that are matched futures; None: every validation file.
# Written from experiments/calibrate_samplers.py --methods pfmap_plus (results/calibration.csv).
MIX = {
    "pfmap_plus": {
        "eth": 0.8,
        "hotel": 0.7,
        "univ": 0.5,
        "zara1": 0.6,
        "zara2": 0.8,
        None: 0.8,
    },
}


def mix_count(mix: float, k: int) -> int:
    """Slots of k that are matched futures: floor(mix k + 1/2), in 0 .. k."""
    if not 0.0 <= float(mix) <= 1.0:
        raise DataError(f"mixture weight must be in 0..1, got {mix}")
    return min(int(np.floor(float(mix) * int(k) + 0.5)), int(k))


@cached_jit(static_argnames=("m",))
def mix_samples(steps, cand, cand_mask, *, m: int):
    """steps [B, k, p, 2], cand [B, >= m, p, 2], cand_mask [B, >= m] -> [B, k, p, 2]: slot j < m is
    candidate j where it is valid (else step sample j), slots m.. the step samples."""
    if m == 0:
        return steps
    head = jnp.where(cand_mask[:, :m, None, None], cand[:, :m], steps[:, :m])
    return jnp.concatenate([head, steps[:, m:]], axis=1)


def mixture_sampler(local: LocalFn, noise: tuple[str, float, float], mix: float, cand_fn) -> SampleFn:
    """A ``SampleFn``: ``step_sampler(local, noise)`` with its first ``mix_count(mix, k)`` slots the
    matched futures of ``cand_fn(batch, m) -> (cand [B, m, p, 2], mask [B, m])``."""
    mix_count(mix, 1)  # checks the range
    steps = step_sampler(local, noise)

    def sampler(batch, k, keys):
        pred, diag, smp = steps(batch, k, keys)
        m = mix_count(mix, k)
        if m == 0:
            return pred, diag, smp
        cand, mask = cand_fn(batch, m)
        out = mix_samples(jnp.asarray(smp, jnp.float32), jnp.asarray(cand, jnp.float32), jnp.asarray(mask, bool),
                          m=m)
        return pred, diag, np.asarray(out, np.float64)

    return sampler


def mixture_note(noise: tuple[str, float, float], mix: float) -> str:
    """The one-line ``sampler_note`` of the mixture."""
    if float(mix) == 0.0:
        return step_note(noise)
    return (f"mixture: a fraction {mix:g} of the samples are the top matched futures (residual form), "
            f"the rest {step_note(noise)}")
