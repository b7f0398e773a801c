"""Personality features (l, v, d) of the PEN model from a long-term history (section 3.2.3).

Written for a batch (``personalities``, [B]); one agent is a batch of one (``personality``).

Readings (METHOD.md section 4, and the choices left to us):

* Segments. The valid history points (``hist_mask``; gaps are closed up, order kept) are
  cut into consecutive, non-overlapping segments of ``f`` points, aligned to the *end*
  so the most recent segment is exactly the observed window. The oldest segment may be
  short; it counts when it holds at least ``min_points`` points (default 3: a two-point
  segment is trivially straight and would only pull ``l`` towards 0).
* Linearity of a segment ``T``, measured in its chord frame (chord from its first to its
  last point, so the value does not depend on world axes): ``max |y - y'| / dx * 100``
  with ``|y - y'|`` the perpendicular distance of a point from the chord line and ``dx``
  the chord length. When ``dx <= still_eps`` the paper's two cases apply: 0 if the agent
  moved within the segment (some point farther than ``still_eps`` from the first), -1 if
  it stood still. ``still_eps`` = 0.1 mm: far below tracking resolution, far above
  float32 noise.
* ``l`` = mean over counted segments; 0 if no segment counts (cannot happen when the
  history contains the ``f`` observed steps).
* ``v`` = mean distance per step over pairs of consecutive history steps that are both
  valid, in metres per step (what phi_v multiplies by ``p``); 0 with fewer than two points.
* ``d`` = mean of ``hist_nn`` over valid steps where it is finite (another agent present).
  An agent that was always alone has no evidence of keeping a distance: ``d`` falls back
  to ``d_alone`` (default 0, which switches phi_dmin off for that agent, since the map
  uses cells with ``dist <= d`` only when ``d > 0``). Never inf or NaN.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.grid import safe_norm
from pfmap_jax.types import first


class Personality(NamedTuple):
    """PEN features of one agent (or ``[B]`` each when batched)."""

    l: jax.Array  # []  linearity (P-factor), percent; -1 for a stationary agent
    v: jax.Array  # []  mean step length (E-factor), metres per step
    d: jax.Array  # []  mean nearest-neighbour distance (N-factor), metres


def segment_linearity(pts, mask, *, still_eps: float = 1e-4):
    """Linearity(T) of one segment. pts [n, 2], mask [n] (valid points) -> [].

    The segment runs from its first valid point to its last valid point.
    """
    n = pts.shape[0]
    idx = jnp.arange(n)
    first = jnp.argmax(mask)
    last = n - 1 - jnp.argmax(mask[::-1])
    a, b = pts[first], pts[last]
    chord = b - a
    dx = safe_norm(chord)
    long_enough = dx > still_eps
    u = chord / jnp.where(long_enough, dx, 1.0)
    rel = pts - a  # [n, 2]
    lateral = jnp.abs(u[0] * rel[:, 1] - u[1] * rel[:, 0])  # [n]  |y - y'| in the chord frame
    in_seg = mask & (idx >= first) & (idx <= last)
    lin = jnp.max(jnp.where(in_seg, lateral, 0.0)) / jnp.where(long_enough, dx, 1.0) * 100.0
    moved = jnp.max(jnp.where(in_seg, safe_norm(rel), 0.0)) > still_eps
    return jnp.where(long_enough, lin, jnp.where(moved, 0.0, -1.0))


def prefix_count(x):
    """Inclusive prefix sum of an int array along its last axis (log-step shifts; exact).

    XLA:CPU turns ``jnp.cumsum`` of ints into an O(L^2) reduce-window; this is 6 shifted
    adds for L = 64.
    """
    n = x.shape[-1]
    s = 1
    while s < n:
        x = x + jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(s, 0)])[..., :n]
        s *= 2
    return x


def pack_history(hist, hist_mask):
    """Valid history points packed at the end in order (gaps closed up):
    ``hist[argsort(mask, stable=True)]`` without a sort. hist [B, L, 2], hist_mask [B, L] ->
    (pts [B, L, 2], msk [B, L]); the packed mask is ``slot >= L - n_valid``.

    The stable order of a boolean mask is a closed form: a valid index's slot is
    ``L - n_valid + (valid before it)``, an invalid one's ``(invalid before it)``. The points
    are copied to their slots by one flat scatter.
    """
    B, L = hist_mask.shape
    m = hist_mask.astype(jnp.int32)
    cv, ci = prefix_count(m), prefix_count(1 - m)
    n_valid = cv[:, -1:]
    slot = jnp.where(hist_mask, (L - n_valid) + cv - 1, ci - 1)  # [B, L]
    idx = (jnp.arange(B, dtype=jnp.int32)[:, None] * L + slot).reshape(-1)
    pts = jnp.zeros((B * L, 2), hist.dtype).at[idx].set(hist.reshape(-1, 2), mode="promise_in_bounds",
                                                       unique_indices=True)
    return pts.reshape(B, L, 2), jnp.arange(L)[None, :] >= (L - n_valid)


def _linearity(pts, msk, f: int, min_points: int, still_eps: float):
    """``l`` of one agent from its packed history: pts [L, 2], msk [L] -> [] (segments of f
    points aligned to the end)."""
    L = pts.shape[0]
    n_seg = -(-L // f)
    pad = n_seg * f - L
    pts = jnp.concatenate([jnp.zeros((pad, 2), pts.dtype), pts], axis=0).reshape(n_seg, f, 2)
    msk = jnp.concatenate([jnp.zeros((pad,), bool), msk], axis=0).reshape(n_seg, f)
    lin = jax.vmap(lambda p, m: segment_linearity(p, m, still_eps=still_eps))(pts, msk)  # [n_seg]
    counted = jnp.sum(msk, axis=1) >= min(min_points, f)  # [n_seg]
    n_counted = jnp.sum(counted)
    l = jnp.where(n_counted > 0, jnp.sum(jnp.where(counted, lin, 0.0)) / jnp.maximum(n_counted, 1), 0.0)
    return l.astype(pts.dtype)


def _mean_step(hist, hist_mask):
    """``v`` of one agent: consecutive valid pairs in the original indexing (a gap is not a
    step). hist [L, 2], hist_mask [L] -> []."""
    steps = safe_norm(hist[1:] - hist[:-1])  # [L-1]
    pair = hist_mask[1:] & hist_mask[:-1]
    n_pair = jnp.sum(pair)
    v = jnp.where(n_pair > 0, jnp.sum(jnp.where(pair, steps, 0.0)) / jnp.maximum(n_pair, 1), 0.0)
    return v.astype(hist.dtype)


def _mean_distance(hist_mask, hist_nn, d_alone: float):
    """``d`` of one agent: valid steps where another agent exists. hist_mask [L], hist_nn [L] -> []."""
    seen = hist_mask & jnp.isfinite(hist_nn)
    n_seen = jnp.sum(seen)
    d = jnp.where(n_seen > 0, jnp.sum(jnp.where(seen, hist_nn, 0.0)) / jnp.maximum(n_seen, 1),
                  jnp.asarray(d_alone, hist_nn.dtype))
    return d.astype(hist_nn.dtype)


def _keywords(*, f: int = 8, min_points: int = 3, still_eps: float = 1e-4, d_alone: float = 0.0):
    """The static keywords of ``personalities``, checked."""
    if f < 2:
        raise ValueError(f"segment length f must be >= 2, got {f}")
    if min_points < 2:
        raise ValueError(f"min_points must be >= 2, got {min_points}")
    return f, min_points, still_eps, d_alone


def personalities(hist, hist_mask, hist_nn, **kw) -> Personality:
    """(l, v, d) of a batch. hist [B, L, 2], hist_mask [B, L] bool, hist_nn [B, L] -> Personality, [B] each.

    ``hist_nn`` is the distance to the nearest other agent at each step (inf if alone).
    Static keywords: ``f`` segment length (8), ``min_points`` smallest short segment that
    counts (3), ``still_eps`` metres under which a chord is zero (1e-4), ``d_alone`` fallback of d (0).
    Inside a jitted caller XLA drops a feature no output reads.
    """
    f, min_points, still_eps, d_alone = _keywords(**kw)
    hist = jnp.asarray(hist)
    hist_mask = jnp.asarray(hist_mask, bool)
    hist_nn = jnp.asarray(hist_nn, hist.dtype)
    pts, msk = pack_history(hist, hist_mask)
    l = jax.vmap(lambda p, m: _linearity(p, m, f, min_points, still_eps))(pts, msk)
    v = jax.vmap(_mean_step)(hist, hist_mask)
    d = jax.vmap(lambda m, n: _mean_distance(m, n, d_alone))(hist_mask, hist_nn)
    return Personality(l, v, d)


def personality(hist, hist_mask, hist_nn, **kw) -> Personality:
    """``personalities`` of one agent: hist [L, 2], hist_mask [L], hist_nn [L] -> Personality, [] each.
    The history is packed as a batch of one; the per-agent features are the ones ``personalities``
    vmaps, so that ``jax.vmap(personality)`` computes what ``personalities`` does."""
    f, min_points, still_eps, d_alone = _keywords(**kw)
    hist = jnp.asarray(hist)
    hist_mask = jnp.asarray(hist_mask, bool)
    hist_nn = jnp.asarray(hist_nn, hist.dtype)
    pts, msk = first(pack_history(hist[None], hist_mask[None]))
    return Personality(_linearity(pts, msk, f, min_points, still_eps), _mean_step(hist, hist_mask),
                       _mean_distance(hist_mask, hist_nn, d_alone))
