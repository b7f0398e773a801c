"""Matching-only baselines Sim-1 and Sim-k (method factories ``sim1``, ``simk``).

The database of a method is ``build_database(ctx.scene, ctx.window)`` (the scene's
training split; all training files when ``ctx.scene`` is None); the candidates come from
``matching.candidates``, in each query's own frame.

Options (``Context.options``), checked when the method is made:
  ``match``    ``fast`` (representative trees, default) or ``exact`` (brute force)
  ``delta``    range-search half-width in Res units (default 2; see ``matching.similarity``)
  ``n_reps``   representatives (default 28)
  ``k``        Sim-k candidates (default 3)
  ``weights``  Sim-k weights: ``inverse`` (default) w_i ~ 1 / (Res_i + eps), ``softmax``
               w_i ~ exp(-Res_i / temperature), or ``uniform``
  ``eps``      inverse weights' offset (default 1 Res = 0.1 m RMS: a perfect match gets
               a large but finite weight)
  ``temperature``  softmax temperature in Res units (default 2 = delta)

Samples (issue 12): ``simk`` draws its modes, the top-k matched futures with k the number
of samples asked for (best first; the seed is not used: the matches are deterministic).
Where the database holds fewer than k matches within the search window, the valid
matches are repeated in order (a query with none stands still, as its Sim-k mean does).
``sim1`` is deterministic (its one match; the same modes would be ``simk``'s).
"""
from __future__ import annotations

import numpy as np

from pfmap_jax.data.database import build_database
from pfmap_jax.errors import check_choice
from pfmap_jax.matching.candidates import DEFAULT_REPS, SIM_WEIGHTS, candidates, matcher_for, sim_weights
from pfmap_jax.matching.index import MATCH_MODES
from pfmap_jax.methods.base import Context, Predictor, local_predictor


def _setup(ctx: Context):
    opts = dict(ctx.options)
    kw = dict(mode=str(opts.get("match", "fast")), delta=float(opts.get("delta", 2.0)))
    check_choice("match", kw["mode"], MATCH_MODES)  # before the (slow) database is built
    db = build_database(ctx.scene, ctx.window)
    m = matcher_for(db, int(opts.get("n_reps", DEFAULT_REPS)))
    return opts, db, m, kw


def make_sim1(ctx: Context) -> Predictor:
    """``sim1``: the future of the most similar database structure."""
    _, db, m, kw = _setup(ctx)

    def fn(batch):
        fut, _, _, _ = candidates(batch, db, m, 1, **kw)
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
    scheme = str(dict(ctx.options).get("weights", "inverse"))
    check_choice("weights", scheme, SIM_WEIGHTS)  # before the (slow) database is built
    opts, db, m, kw = _setup(ctx)
    k = int(opts.get("k", 3))
    eps, temp = float(opts.get("eps", 1.0)), float(opts.get("temperature", 2.0))

    def fn(batch):
        fut, mask, res, _ = candidates(batch, db, m, k, **kw)
        w = sim_weights(res, mask, scheme, eps=eps, temperature=temp)
        return np.einsum("bk,bkpc->bpc", w, fut)

    def sampler(batch, n, keys):
        fut, mask, _, _ = candidates(batch, db, m, n, **kw)
        return fn(batch), None, top_modes(np.asarray(fut), np.asarray(mask))

    return local_predictor(fn, sampler, "the top-k matched futures as modes (seed not used)")
