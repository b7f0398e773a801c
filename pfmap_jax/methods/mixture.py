"""pfmap_plus's sampler: the matched candidates' futures mixed with noisy steps around the prediction.

Why. Noisy steps around pfmap_plus's prediction alone (``noisy_steps``, mix 0) lost the
validation KDE NLL to the noisy-CV sampler on every scene although the prediction itself is
the better one (``results/calibration.md`` compares both on the same validation windows). A
prototype on those windows (not kept as a script) found no noise structure that closes the
gap: noisy CV's own cloud moved onto the pfmap_plus prediction still lost on three of five
scenes; a constant turn rate per sample, a per-sample speed multiplier or an isotropic noise
floor were no better than the random walk; the loss sits mostly in slow agents (a last step
under 2 cm), where the NLL is very sensitive to the exact mean. A cloud around one mean cannot
cover the futures the mean does not predict (a turn, a stop, a start); the matched candidates,
the personality-aware matching of the paper's method (``matching.candidates``), are such
alternatives, observed in the training crowds.

The K samples of an agent are::

    slots 0 .. m-1   the top-m matched futures, best first, in residual form: the query's own
                     constant velocity plus each match's deviation from its own,
                     ``fut_i(t) - t v_i + t v_q`` (``candidates(..., residual=True)``; agent frame,
                     so at the agent's speed); a slot whose match is missing (the database holds
                     fewer than m within the search window) takes step sample j instead;
    slots m .. K-1   noisy steps around the prediction (``noisy_steps``, the same draws as
                     without the mixture),

with ``m = floor(mix * K + 1/2)``. ``mix = 0`` is the noisy-steps sampler exactly (the same
samples from the same seed); ``mix = 1`` is ``simk``'s modes in residual form. The candidates
carry no randomness, so the samples stay reproducible from the seed (each row's key,
``methods.base.row_keys``). A standing agent (v = 0) gets its matches' deviations and standing
step samples: finite, and the KDE adds its documented jitter where they coincide.

``MIX``: the mixture weight chosen per leave-one-out scene (and once on every validation file,
None) on the validation KDE NLL of 20 samples at p = 12, jointly with the step noise
(``noisy_steps.STEP_NOISE``), by ``experiments/calibrate_samplers.py``, whose validation
candidates leave each validation window's own sequence out of the database (as the test scene
is absent from its database); ``tests/methods/test_samplers.py`` checks the table against
``results/calibration.csv``. Never chosen on min-ADE or on a test split.
"""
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
    """A ``SampleFn``: ``noisy_steps.step_sampler(local, noise)`` with its first ``mix_count(mix, k)``
    slots replaced by matched futures.

    cand_fn: ``(batch, m) -> (cand [B, m, p, 2] agent frame, mask [B, m] bool)``, the top-m
    matches in residual form (read only from the observed windows; called only when m > 0).
    """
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
