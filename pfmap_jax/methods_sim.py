"""Matching-only baselines Sim-1 and Sim-k, and the candidates the full model uses.

The database of a method is ``build_database(ctx.scene, ctx.window)`` (the scene's
training split; all training files when ``ctx.scene`` is None). A structure's future is
stored in its own agent frame, which is the frame a prediction is made in, so a
candidate's future *is* the query's predicted future in the query's frame.

Options (``Context.options``):
  ``match``    ``fast`` (representative trees, default) or ``exact`` (brute force)
  ``delta``    range-search half-width in Res units (default 2; see ``similarity``)
  ``n_reps``   representatives (default 28)
  ``k``        Sim-k candidates (default 3)
  ``weights``  Sim-k weights: ``inverse`` (default) w_i ~ 1 / (Res_i + eps), ``softmax``
               w_i ~ exp(-Res_i / temperature), or ``uniform``
  ``eps``      inverse weights' offset (default 1 Res = 0.1 m RMS: a perfect match gets
               a large but finite weight)
  ``temperature``  softmax temperature in Res units (default 2 = delta)
"""
from __future__ import annotations

import numpy as np

from . import matching, similarity
from .io import DataError
from .methods import Context, local_predictor, register

_MATCHERS: dict = {}


def matcher_for(db, n_reps: int = 28) -> matching.Matcher:
    """The (cached, in-process) representative index of a database."""
    key = (id(db.descriptor), int(n_reps))
    hit = _MATCHERS.get(key)
    if hit is None or hit[0] is not db.descriptor:
        hit = (db.descriptor, matching.build_matcher(db.descriptor, n_reps))
        _MATCHERS[key] = hit
    return hit[1]


def candidates(
    batch,
    db,
    matcher: matching.Matcher,
    k: int = 3,
    *,
    mode: str = "fast",
    delta: float = 2.0,
    capacity: int | None = None,
    desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig(),
    residual: bool = False,
):
    """Top-k matched futures of every query (agent frames, best first).

    ``residual=True`` (a measured deviation, off in the paper) hands the query each
    match's deviation from its own constant-velocity extrapolation, added to the query's:
    ``fut_i(t) - t * v_i + t * v_q`` with v the last observed displacement of the match
    and of the query.

    Returns ``cand_fut [B, k, p, 2]`` (zeros where masked), ``cand_mask [B, k]`` (False
    where the database holds fewer than k structures), ``res [B, k]`` (Res units, inf
    where masked) and ``scored [B]`` (structures whose Res was computed).
    """
    p = batch.fut.shape[1]
    if db.fut.shape[1] != p:
        raise DataError(f"database horizon {db.fut.shape[1]} differs from the queries' {p}")
    if batch.size == 0:
        return np.zeros((0, k, p, 2)), np.zeros((0, k), bool), np.zeros((0, k)), np.zeros(0, np.int64)
    q = similarity.batch_descriptors(batch, desc_cfg)
    r = matching.match(matcher, q, k, mode, delta=delta, capacity=capacity)
    ok = r.idx >= 0
    idx = np.maximum(r.idx, 0)
    fut = db.fut[idx]  # [B, k, p, 2]
    if residual:
        t = np.arange(1, p + 1)[:, None]  # [p, 1]
        v_c = db.obs[idx, -1] - db.obs[idx, -2]  # [B, k, 2]
        v_q = np.asarray(batch.obs[:, -1] - batch.obs[:, -2])  # [B, 2]
        fut = fut + t * (v_q[:, None, None, :] - v_c[:, :, None, :])
    fut = np.where(ok[..., None, None], fut, 0.0)
    return fut, ok, r.res, r.scored


def sim_weights(res, mask, scheme: str = "inverse", *, eps: float = 1.0, temperature: float = 2.0):
    """Sim-k weights [B, k] (rows sum to 1 over the unmasked candidates)."""
    res = np.where(mask, res, np.inf)
    if scheme == "inverse":
        w = np.where(mask, 1.0 / (np.where(mask, res, 0.0) + eps), 0.0)
    elif scheme == "softmax":
        z = -(res - res.min(axis=1, keepdims=True)) / temperature
        w = np.where(mask, np.exp(np.where(mask, z, 0.0)), 0.0)
    elif scheme == "uniform":
        w = mask.astype(float)
    else:
        raise DataError(f"unknown Sim-k weights {scheme!r}; choose inverse, softmax or uniform")
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)


def _setup(ctx: Context):
    from .database import build_database

    opts = dict(ctx.options)
    db = build_database(ctx.scene, ctx.window)
    m = matcher_for(db, int(opts.get("n_reps", 28)))
    kw = dict(mode=str(opts.get("match", "fast")), delta=float(opts.get("delta", 2.0)))
    return opts, db, m, kw


@register("sim1", "Sim-1: the future of the most similar database structure")
def _sim1(ctx: Context):
    _, db, m, kw = _setup(ctx)

    def fn(batch):
        fut, _, _, _ = candidates(batch, db, m, 1, **kw)
        return fut[:, 0]

    return local_predictor(fn)


@register("simk", "Sim-k: weighted mean of the top-k matched futures (k=3, weights 1/(Res+eps))")
def _simk(ctx: Context):
    opts, db, m, kw = _setup(ctx)
    k = int(opts.get("k", 3))
    scheme = str(opts.get("weights", "inverse"))
    eps, temp = float(opts.get("eps", 1.0)), float(opts.get("temperature", 2.0))

    def fn(batch):
        fut, mask, res, _ = candidates(batch, db, m, k, **kw)
        w = sim_weights(res, mask, scheme, eps=eps, temperature=temp)
        return np.einsum("bk,bkpc->bpc", w, fut)

    return local_predictor(fn)
