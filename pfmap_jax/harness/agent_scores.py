"""Per-agent scores of one batch's predictions and samples, streamed in chunks. Host-side driver
of the jitted metrics in ``distribution``, ``collisions`` and ``categories``.

``score_rows`` turns a prediction [B, p, 2] and samples [B, k', p, 2] (world) into one row per
agent: ADE/FDE, best-of-k, KDE NLL, Col-II, Col-I and TrajNet++ type. Conventions (``RULES``,
printed with every sampled run):

* ``min_ade_k`` / ``min_fde_k`` over the first ``k`` samples, ``nll_kde`` over the first ``s``;
* ``col_gt`` (Col-II): the others are every agent seen in the window's observed frames
  (``data.others``), uncapped, not the K nearest of ``Batch.nbr_fut``;
* ``col_pred`` (Col-I): sample j against sample j of every other scored agent of the window;
* ``type``: Types I-IV from the truth and the K nearest neighbours.

Rows are cut into chunks of whole windows so that the pair arrays stay under ``_BUDGET``."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.data.others import WindowOthers, window_of
from pfmap_jax.harness.categories import trajectory_type
from pfmap_jax.harness.checks import as_float
from pfmap_jax.harness.collisions import PERSON_RADIUS, other_collisions, pair_collisions, window_pairs
from pfmap_jax.harness.distribution import MIN_OF_K_RULE, SGAN_MIN_NOTE, kde_nll
from pfmap_jax.memo import IdentityCache
from pfmap_jax.types import Batch, to_world

_BUDGET = 1 << 23  # elements of one [rows or pairs, k, p] collision array
_KEEP = 1 << 25  # true future coordinates of a batch whose chunks are kept (univ's test split: 5.8e5)

RULES = (
    MIN_OF_K_RULE,
    SGAN_MIN_NOTE,
    "nll_kde: per agent and future step a Gaussian KDE (Scott) of the S samples, log-density of "
    "the truth clipped below at -20, mean over steps and agents, negated (Trajectron++); empty for k = 1.",
    "col_gt / col_pred: TrajNet++ Col-II / Col-I as fractions of samples (radius 0.1 m, 3 points per "
    "segment): against the true futures of every agent seen in the window's observed frames (no cap) / "
    "against sample j of the other scored agents of the same window.",
)


class RowScores(NamedTuple):
    """One entry per agent of the batch (host NumPy)."""

    ade: np.ndarray  # [B] of the single prediction
    fde: np.ndarray  # [B]
    min_ade_k: np.ndarray  # [B] over the first k samples
    min_fde_k: np.ndarray  # [B]
    nll_kde: np.ndarray  # [B] (NaN when k = 1)
    col_gt: np.ndarray  # [B] fraction of the k samples colliding with a true neighbour
    col_pred: np.ndarray  # [B] fraction colliding with the same-index sample of a window mate
    type: np.ndarray  # [B] int TrajNet++ type 1..4 (0 when not asked for)


def window_ids(batch: Batch) -> np.ndarray:
    """[B] int: the window of each row, one id per (scene file, first observed frame)."""
    if batch.size == 0:
        return np.zeros(0, np.int64)
    key = np.char.add(np.asarray(batch.scene, str), np.char.add("|", np.asarray(batch.start_frame).astype(str)))
    return np.unique(key, return_inverse=True)[1].reshape(-1).astype(np.int64)


def window_chunks(wid: np.ndarray, cap: int):
    """Row index arrays covering ``0 .. B-1``, each a union of whole windows with at most
    ``cap`` rows (or one whole window when that alone is larger)."""
    order = np.argsort(wid, kind="stable")
    ws = wid[order]
    starts = np.flatnonzero(np.r_[True, ws[1:] != ws[:-1]]) if len(ws) else np.zeros(0, int)
    lo, out = 0, []
    for s, e in zip(starts, np.r_[starts[1:], len(ws)]):
        if e - lo > cap and s > lo:
            out.append(order[lo:s])
            lo = s
    if lo < len(ws):
        out.append(order[lo:])
    return out


_FRAMES = IdentityCache(4)  # (fut, origin, rotation) -> the true futures in world coordinates


def world_future(batch: Batch) -> np.ndarray:
    """The true futures in world coordinates [B, p, 2] ``to_world`` of ``batch.fut``). They do
    not depend on the method, so the last few batches' are kept (by the identity of the three
    arrays they come from): every method scored on a batch reuses them."""
    return _FRAMES.get((batch.fut, batch.origin, batch.rotation),
                       lambda: to_world(batch.fut, batch.origin, batch.rotation))


_WIDS = IdentityCache(4)  # (scene, start_frame) -> window ids: every method scored on a batch


def _window_ids(batch: Batch) -> np.ndarray:
    return _WIDS.get((batch.scene, batch.start_frame), lambda: window_ids(batch))


_OTHER_ROWS = IdentityCache(4)  # (scene, start_frame, others' windows) -> each row's window in others


def _others_rows(batch: Batch, others: WindowOthers) -> np.ndarray:
    return _OTHER_ROWS.get((batch.scene, batch.start_frame, others.scene, others.start_frame),
                           lambda: window_of(others, batch.scene, batch.start_frame))


_FLAT = IdentityCache(4)  # others' arrays -> (boxes [W, M, 4], largest |coordinate|, futures [W M, p, 2], mask)


def _flat_others(others: WindowOthers):
    """The others' futures as one list of W M entries on the device (sent once per ``WindowOthers``),
    the bounding box (x0, x1, y0, y1) of each other's present future positions (inf: none) and the
    largest coordinate (for the rounding margin)."""
    def make():
        m, x, y = others.fut_mask, others.fut[..., 0], others.fut[..., 1]
        box = np.stack([np.where(m, x, np.inf).min(-1), np.where(m, x, -np.inf).max(-1),
                        np.where(m, y, np.inf).min(-1), np.where(m, y, -np.inf).max(-1)], axis=-1)
        W, M, p = m.shape
        return (box, float(np.abs(others.fut).max(initial=0.0)), as_float(others.fut.reshape(W * M, p, 2)),
                jnp.asarray(m.reshape(W * M, p)))
    return _FLAT.get((others.fut, others.fut_mask), make)


def gt_collisions(pred, win, agent_id, others: WindowOthers) -> np.ndarray:
    """Col-II of each sample: pred [n', k, p, 2] (rows past n padding), win [n] the row's window in
    ``others``, agent_id [n] -> [n, k] bool. Only pairs whose bounding boxes come within twice the
    radius are tested (the all-pairs result), in power-of-two blocks under ``_BUDGET``."""
    win = np.asarray(win, np.int64)
    n, k, p = len(win), pred.shape[1], pred.shape[2]
    box, big, fut, mask = _flat_others(others)
    M = box.shape[1]
    host = np.asarray(pred[:n], np.float64).reshape(n, k * p, 2)
    x, y = host[..., 0], host[..., 1]  # [n, k p] each (10x faster to reduce than the [n, k, p, 2] axes)
    lo = np.stack([x.min(axis=1), y.min(axis=1)], axis=1)  # [n, 2]
    hi = np.stack([x.max(axis=1), y.max(axis=1)], axis=1)
    scale = max(big, float(np.abs(lo).max(initial=0.0)), float(np.abs(hi).max(initial=0.0)))
    reach = 2 * PERSON_RADIUS + 1e-3 + 1e-6 * scale  # float32 keeps 1.2e-7 of the coordinates
    lo, hi = lo - reach, hi + reach
    ob = box[win]  # [n, M, 4]
    near = ((ob[..., 0] <= hi[:, None, 0]) & (ob[..., 1] >= lo[:, None, 0]) & (ob[..., 2] <= hi[:, None, 1])
            & (ob[..., 3] >= lo[:, None, 1]))
    near &= others.agent_id[win] != np.asarray(agent_id, np.float64)[:, None]
    row, col = np.nonzero(near)
    other = win[row] * M + col
    out = np.zeros((n, k), bool)
    if not len(row):
        return out
    dev = as_float(pred)
    block = max(256, 1 << max((_BUDGET // (k * p)).bit_length() - 1, 0))
    for a in range(0, len(row), block):
        r, q = row[a:a + block], other[a:a + block]
        size = max(256, 1 << (len(r) - 1).bit_length())
        hit = other_collisions(dev, fut, mask, _pad(r, size), _pad(q, size), _pad(np.ones(len(r), bool), size, False))
        out |= np.asarray(hit)[:n]
    return out


def _pad(a, n: int, fill=0):
    """a [b, ...] -> [n, ...]: extra rows ``fill`` (n >= b)."""
    a = np.asarray(a)
    return np.concatenate([a, np.full((n - a.shape[0],) + a.shape[1:], fill, a.dtype)]) if n > a.shape[0] else a


class _Chunk(NamedTuple):
    """The method-independent inputs of one chunk of rows, padded to m rows, on the device."""

    rows: np.ndarray  # [n] row indices of the batch
    m: int  # padded rows
    truth: jax.Array  # [m, p, 2] world
    pair_a: jax.Array  # [P] int32 rows of the chunk that share a window with pair_b (a < b once)
    pair_b: jax.Array  # [P] int32
    pair_valid: jax.Array  # [P] bool (P padded to a power of two: few compiled shapes)


# the batch arrays the chunks come from, and (cap, x64) -> chunks: 4 batches, each scored
# with k = 1 (deterministic methods) and k = K (sampled ones)
_CHUNKS = IdentityCache(8)


def _chunks(batch: Batch, wid, cap: int, truth):
    """Every chunk's method-independent inputs (``_Chunk``), kept for the last few batches so that
    the methods scored on one batch share them; a batch over ``_KEEP`` elements is streamed."""
    if truth.size > _KEEP:
        return (_chunk(wid, rows, cap, truth) for rows in window_chunks(wid, cap))
    src = (batch.fut, batch.origin, batch.rotation, batch.scene, batch.start_frame)
    return _CHUNKS.get(src, lambda: [_chunk(wid, rows, cap, truth) for rows in window_chunks(wid, cap)],
                       extra=(cap, bool(jax.config.jax_enable_x64)))


def _chunk(wid, rows, cap: int, truth) -> _Chunk:
    m = max(len(rows), cap)
    a, b = window_pairs(wid[rows])
    n = max(256, 1 << (len(a) - 1).bit_length()) if len(a) else 256
    valid = _pad(np.ones(len(a), bool), n, False)
    return _Chunk(rows, m, as_float(_pad(truth[rows], m)), jnp.asarray(_pad(a, n), jnp.int32),
                  jnp.asarray(_pad(b, n), jnp.int32), jnp.asarray(valid))


def score_rows(batch: Batch, world, samples, *, k: int, s: int, others: WindowOthers,
               types: bool = False) -> RowScores:
    """Scores of every row: world [B, p, 2], samples [B, k', p, 2] with k' >= max(k, s) (a
    deterministic method passes world[:, None], k = s = 1); ``others`` from
    ``data.windows.scene_others``. Padded shapes compile once per (k, s, p)."""
    world, samples = np.asarray(world, np.float64), np.asarray(samples, np.float64)
    B, p = world.shape[:2]
    truth = world_future(batch)
    d = np.linalg.norm(world - truth, axis=-1)  # [B, p]
    out = {n: np.zeros(B) for n in ("min_ade_k", "min_fde_k", "nll_kde", "col_gt", "col_pred")}
    typ = np.zeros(B, np.int32)
    if B == 0:
        return RowScores(d.mean(axis=1), d[:, -1], *out.values(), typ)
    wid = _window_ids(batch)
    win = _others_rows(batch, others)
    nk = batch.nbr.shape[1]
    # a row has at most this many window mates (rounded up to a multiple of 8, as when it was the
    # padded width of the mate arrays: the chunks are the ones they were)
    mates = -(-max(int(np.bincount(wid).max()) - 1, 1) // 8) * 8
    cap = max(1, min(B, _BUDGET // (k * max(nk, mates) * p)))
    for c in _chunks(batch, wid, cap, truth):
        rows, n, m = c.rows, len(c.rows), c.m
        smp = _pad(samples[rows], m)  # [m, k', p, 2]
        # best-of-k on the host in float64 (distribution.min_of_k's rule; JAX's float32 of world
        # coordinates would put k = 1 a few 1e-7 m off the ade column)
        err = np.linalg.norm(samples[rows, :k] - truth[rows, None], axis=-1)  # [n, k, p]
        out["min_ade_k"][rows], out["min_fde_k"][rows] = err.mean(axis=2).min(axis=1), err[:, :, -1].min(axis=1)
        out["nll_kde"][rows] = np.asarray(kde_nll(smp[:, :s], c.truth))[:n] if s > 1 else np.nan
        out["col_gt"][rows] = gt_collisions(smp[:, :k], win[rows], batch.agent_id[rows], others).mean(axis=1)
        # Col-I: sample j against sample j of the window mates, each pair of the chunk once
        hit = pair_collisions(smp[:, :k], c.pair_a, c.pair_b, c.pair_valid)
        out["col_pred"][rows] = np.asarray(hit)[:n].mean(axis=1)
        if types:
            cb = batch.take(rows)
            typ[rows] = np.asarray(trajectory_type(*(_pad(a, m) for a in (cb.obs, cb.fut, cb.nbr, cb.nbr_mask,
                                                                        cb.nbr_fut, cb.nbr_fut_mask))))[:n]
    return RowScores(d.mean(axis=1), d[:, -1], out["min_ade_k"], out["min_fde_k"], out["nll_kde"],
                     out["col_gt"], out["col_pred"], typ)
