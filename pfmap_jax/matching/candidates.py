"""Matched candidates of a batch of queries, the Sim-k weights, and the one matcher cache.

A structure's future is stored in its own agent frame, the frame a prediction is made in, so a
candidate's future is the query's predicted future. ``matcher_for`` is the only cache of
representative indices (``without=``: leave-one-sequence-out, for ``tune``). Host-side."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError
from pfmap_jax.matching import similarity
from pfmap_jax.matching.index import Matcher, MatchResult, build_matcher, match
from pfmap_jax.memo import IdentityCache
from pfmap_jax.types import Database

SIM_WEIGHTS = ("inverse", "softmax", "uniform")
DEFAULT_REPS = 28  # representatives (the paper's m)

_MATCHERS: dict = {}
# the descriptors of a batch and its matches, by the identity of the arrays they are read
# from: Sim-1, Sim-k and pfmap match the same batch of an evaluation against the same index
# (Sim-k and pfmap with the same k and mode: one match between them)
_DESCRIPTORS = IdentityCache(8)
_MATCHES = IdentityCache(16)


def matcher_for(db: Database, n_reps: int = DEFAULT_REPS, *, without: str | None = None) -> Matcher:
    """The cached representative index of a database; ``without``: of the rows not from that
    sequence (its row r is ``rows_without(db, without)[r]``; ``DataError`` when none is left)."""
    key = (id(db.descriptor), int(n_reps), without)
    hit = _MATCHERS.get(key)
    if hit is None or hit[0] is not db.descriptor:
        if without is None:
            desc = db.descriptor
        else:
            rows = rows_without(db, without)
            if rows.size == 0:
                raise DataError(f"no database structure outside {without!r}")
            desc = jnp.asarray(db.descriptor[rows])
        hit = (db.descriptor, build_matcher(desc, n_reps))
        _MATCHERS[key] = hit
    return hit[1]


def rows_without(db: Database, stem: str) -> np.ndarray:
    """Database rows not from sequence ``stem`` (ascending) -> [n] int."""
    return np.flatnonzero(db.scene != stem)


def candidates(batch, db: Database, matcher: Matcher, k: int = 3, *, mode: str = "fast", delta: float = 2.0,
               capacity: int | None = None, desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig(),
               residual: bool = False):
    """Top-k matched futures of every query (agent frames, best first).

    ``residual=True`` hands each match's deviation from its own constant-velocity extrapolation,
    added to the query's: ``fut_i(t) - t v_i + t v_q``.

    Returns: cand_fut [B, k, p, 2] (zeros where masked), cand_mask [B, k], res [B, k] (Res, inf
    where masked), scored [B] (structures scored); p is the database's horizon."""
    p = db.fut.shape[1]
    if batch.size == 0:
        return np.zeros((0, k, p, 2)), np.zeros((0, k), bool), np.zeros((0, k)), np.zeros(0, np.int64)
    r = matched(batch, matcher, k, mode, delta=delta, capacity=capacity, desc_cfg=desc_cfg)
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


def matched(batch, matcher: Matcher, k: int, mode: str, *, delta: float = 2.0, capacity: int | None = None,
            desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig()) -> MatchResult:
    """``match`` of the batch's descriptors, kept by the identity of the batch's arrays and of
    the index (neither is changed in place once built) for the last few (k, mode, delta,
    capacity): a second method asking for the same match of the same batch reads the first's."""
    src = (batch.obs, batch.nbr, batch.nbr_mask)
    q = _DESCRIPTORS.get(src, lambda: similarity.batch_descriptors(batch, desc_cfg), extra=desc_cfg)
    return _MATCHES.get(src + (matcher,), lambda: match(matcher, q, k, mode, delta=delta, capacity=capacity),
                        extra=(desc_cfg, int(k), mode, float(delta), capacity))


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
        raise DataError(f"unknown Sim-k weights {scheme!r}; choose from {', '.join(SIM_WEIGHTS)}")
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
