"""Matching-only baselines Sim-1 and Sim-k (method factories ``sim1``, ``simk``).

The database is ``build_database(ctx.scene, ctx.window)``; options (``methods.options``):
``match``, ``delta``, ``n_reps``, and for Sim-k ``k``, ``weights`` (``inverse`` 1 / (Res + eps),
``softmax`` exp(-Res / temperature), ``uniform``), ``eps`` and ``temperature``. ``simk``
samples its modes, the top-k matches (deterministic; missing ones repeat the valid ones in
order). ``sim1`` takes the best of the top-``SHORTLIST`` match by re-scored Res, so both
share one match per batch (the same structure as a k = 1 match on all bundled splits)."""
from __future__ import annotations

import numpy as np

from pfmap_jax.data.database import build_database
from pfmap_jax.matching.candidates import candidates, matcher_for, sim_weights
from pfmap_jax.methods.base import Context, Predictor, local_predictor
from pfmap_jax.methods.options import resolve


def _setup(ctx: Context, method: str):
    o = resolve(method, ctx.options)  # before the (slow) database is built
    db = build_database(ctx.scene, ctx.window, exclude=frozenset(ctx.exclude))
    m = matcher_for(db, o["n_reps"])
    return o, db, m, dict(mode=o["match"], delta=o["delta"])


SHORTLIST = 3  # matches that sim1 takes its best from: simk's default k (module docstring)


def make_sim1(ctx: Context) -> Predictor:
    """``sim1``: the future of the most similar database structure."""
    _, db, m, kw = _setup(ctx, "sim1")

    def fn(batch):
        fut, _, _, _ = candidates(batch, db, m, SHORTLIST, **kw)
        return fut[:, 0]

    return local_predictor(fn, sampler_note="deterministic: the single best match")


def top_modes(fut, mask):
    """The matched futures as k modes, masked ones replaced by the valid ones in order.
    fut [B, k, p, 2], mask [B, k] -> [B, k, p, 2] (zeros for a row without any match)."""
    k = mask.shape[1]
    n = mask.sum(axis=1)  # [B]
    order = np.argsort(~mask, axis=1, kind="stable")  # valid matches first, best first
    pick = np.take_along_axis(order, np.arange(k)[None, :] % np.maximum(n, 1)[:, None], axis=1)
    modes = np.take_along_axis(fut, pick[:, :, None, None], axis=1)
    return np.where((n > 0)[:, None, None, None], modes, 0.0)


def make_simk(ctx: Context) -> Predictor:
    """``simk``: the weighted mean of the top-k matched futures."""
    o, db, m, kw = _setup(ctx, "simk")
    k, scheme, eps, temp = o["k"], o["weights"], o["eps"], o["temperature"]

    def fn(batch):
        fut, mask, res, _ = candidates(batch, db, m, k, **kw)
        w = sim_weights(res, mask, scheme, eps=eps, temperature=temp)
        return np.einsum("bk,bkpc->bpc", w, fut)

    def sampler(batch, n, keys):
        fut, mask, _, _ = candidates(batch, db, m, n, **kw)
        return fn(batch), None, top_modes(np.asarray(fut), np.asarray(mask))

    return local_predictor(fn, sampler, "the top-k matched futures as modes (seed not used)")
