"""TrajNet++ collision rates of sampled predictions: Col-II against the ground-truth
others (``collisions``, or ``other_collisions`` with the (row, other) pairs given), Col-I
among the predictions of one window (``col_pred_pairs``, rows paired by ``window_pairs``).

Follows TrajNet++ ``collision()`` (trajnetplusplustools metrics.py): radius 0.1 m, 3
points per segment, over the frames two paths have in common. Shapes as in
``distribution`` (B agents, k samples, K others, p future steps); jitted, batched over
agents; bad shapes raise a one-line ``DataError``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.harness.checks import as_float, check_xy, need

PERSON_RADIUS = 0.1  # metres: TrajNet++ collision(person_radius=0.1)
INTER_PARTS = 2  # TrajNet++ collision(inter_parts=2): 3 points per segment


@cached_jit(static_argnames=("parts",))
def _collide(path, other, mask, radius, parts):
    """path, other [..., p, 2], mask [..., p] -> [...] bool (TrajNet++'s test, ``collisions``).

    One unrolled backward pass over the p frames: ``fx, fy`` hold the offset at the next common
    frame. x and y are separate time-major arrays so XLA vectorises over the pairs."""
    p = path.shape[-2]
    other = jnp.where(mask[..., None], other, 0.0)  # masked frames may hold NaN
    d0 = path - other
    dx, dy = jnp.moveaxis(d0[..., 0], -1, 0), jnp.moveaxis(d0[..., 1], -1, 0)  # [p, ...]
    mk = jnp.moveaxis(mask, -1, 0)
    lim = (2.0 * radius) ** 2
    fx, fy = jnp.zeros_like(dx[0]), jnp.zeros_like(dy[0])  # offset at the next common frame
    has = jnp.zeros(mk.shape[1:], bool)  # a common frame after t exists
    out = jnp.zeros(mk.shape[1:], bool)
    for t in range(p - 1, -1, -1):
        ax, ay = dx[t], dy[t]
        hit = jnp.zeros(mk.shape[1:], bool)
        # The i-th points of the two segments differ by d0 + (d1 - d0) * i / parts, d0 and d1
        # the offsets at the segment's two frames (np.linspace's points, to rounding).
        for i in range(parts + 1):
            ex, ey = (fx, fy) if i == parts else (ax + (fx - ax) * (i / parts), ay + (fy - ay) * (i / parts))
            hit = hit | (ex * ex + ey * ey <= lim)
        out = out | (mk[t] & has & hit)
        fx, fy = jnp.where(mk[t], ax, fx), jnp.where(mk[t], ay, fy)
        has = has | mk[t]
    return out


def collisions(pred, others, others_mask, *, person_radius: float = PERSON_RADIUS,
               inter_parts: int = INTER_PARTS) -> jax.Array:
    """Which samples collide with some other agent, TrajNet++ style.

    Args: pred [B, k, p, 2]; others [B, K, p, 2] or per sample [B, k, K, p, 2]; others_mask
    [B, K, p] or [B, k, K, p] (present at future frame t). Returns [B, k] bool.

    Per (sample, other) pair the common frames are kept in order, consecutive ones form segments
    (across the other's gaps, as TrajNet++), ``inter_parts + 1`` points are placed on each
    segment, and the pair collides when some i-th points are within 2 * person_radius (<=).
    Fewer than two common frames never collide."""
    pred, others = as_float(pred), as_float(others)
    mask = jnp.asarray(others_mask, bool)
    check_xy(pred, 4, "collisions pred", "[B, k, p, 2]")
    b, k, p, _ = pred.shape
    need(k > 0, "collisions: k = 0 samples per agent; need k >= 1")
    need(p > 0, "collisions: p = 0 future steps; need p >= 1")
    need(others.ndim in (4, 5) and others.shape[-1] == 2,
          f"collisions others: expected [B, K, p, 2] or [B, k, K, p, 2], got {tuple(others.shape)}")
    if others.ndim == 4:
        others = others[:, None]
    if mask.ndim == 3:
        mask = mask[:, None]
    kk = others.shape[2]
    need(others.shape[0] == b and others.shape[1] in (1, k) and others.shape[3] == p,
          f"collisions: others {tuple(others.shape)} does not match pred {tuple(pred.shape)}")
    need(mask.ndim == 4 and mask.shape[0] == b and mask.shape[1] in (1, k) and mask.shape[2:] == (kk, p),
          f"collisions: others_mask {tuple(np.shape(others_mask))} does not match others {tuple(others.shape)}")
    need(int(inter_parts) >= 1, f"collisions: inter_parts must be >= 1, got {inter_parts}")
    dtype = jnp.result_type(pred, others)
    return _collisions(pred.astype(dtype), others.astype(dtype), mask, jnp.asarray(person_radius, dtype),
                       int(inter_parts))


@cached_jit(static_argnames=("parts",))
def _collisions(pred, others, mask, radius, parts):
    """pred [B, k, p, 2], others [B, 1 or k, K, p, 2], mask [B, 1 or k, K, p] -> [B, k] bool.
    Broadcast inside the jit, so XLA fuses it rather than materialising [B, k, K, p, 2] copies."""
    b, k, p, _ = pred.shape
    full = (b, k, others.shape[2], p)
    path = jnp.broadcast_to(pred[:, :, None], full + (2,))
    other = jnp.broadcast_to(others, full + (2,))
    hit = _collide(path, other, jnp.broadcast_to(mask, full), radius, parts)  # [B, k, K]
    return jnp.any(hit, axis=-1)


def window_pairs(window_id) -> tuple[np.ndarray, np.ndarray]:
    """Every unordered pair of rows that share a window, once. window_id [B] int -> (a [P],
    b [P]) int64 rows, a < b, P = sum over windows of n (n - 1) / 2 (0 when every window has one
    agent). Host-side NumPy, no Python loop over agents."""
    wid = np.asarray(window_id)
    need(wid.ndim == 1, f"window_id: expected shape [B], got {wid.shape}")
    need(wid.size == 0 or np.issubdtype(wid.dtype, np.integer), f"window_id: expected integers, got {wid.dtype}")
    if wid.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.argsort(wid, kind="stable")
    _, start, inverse, count = np.unique(wid[order], return_index=True, return_inverse=True, return_counts=True)
    pos = np.arange(wid.size)  # position in sorted order
    later = start[inverse] + count[inverse] - 1 - pos  # partners after this position in its window
    first = np.repeat(pos, later)
    step = np.arange(first.size) - np.repeat(np.cumsum(later) - later, later) + 1
    return order[first], order[first + step]


def col_pred_pairs(window_id, pred, *, person_radius: float = PERSON_RADIUS,
                   inter_parts: int = INTER_PARTS) -> jax.Array:
    """TrajNet++ Col-I: window_id [B], pred [B, k, p, 2] -> [B, k] bool; sample j of agent b against
    sample j of every other row of its window (``window_pairs``)."""
    pred = as_float(pred)
    check_xy(pred, 4, "col_pred_pairs pred", "[B, k, p, 2]")
    a, b = window_pairs(window_id)
    rows = np.shape(window_id)[0]
    need(rows == pred.shape[0], f"col_pred_pairs: window_id has {rows} rows, pred {pred.shape[0]}")
    return pair_collisions(pred, a, b, np.ones(a.shape, bool), person_radius=person_radius, inter_parts=inter_parts)


def pair_collisions(pred, a, b, valid, *, person_radius: float = PERSON_RADIUS,
                    inter_parts: int = INTER_PARTS) -> jax.Array:
    """Col-I with the pairs given: pred [B, k, p, 2]; a, b, valid [P] (``window_pairs``) ->
    [B, k] bool. Each unordered pair is tested once (the test is symmetric bit for bit)."""
    pred = as_float(pred)
    check_xy(pred, 4, "pair_collisions pred", "[B, k, p, 2]")
    a, b, valid = jnp.asarray(a, jnp.int32), jnp.asarray(b, jnp.int32), jnp.asarray(valid, bool)
    need(a.ndim == 1 and a.shape == b.shape == valid.shape,
         f"pair_collisions: a {a.shape}, b {b.shape} and valid {valid.shape} must be [P]")
    need(int(inter_parts) >= 1, f"collisions: inter_parts must be >= 1, got {inter_parts}")
    return _pair_collisions(pred, a, b, valid, jnp.asarray(person_radius, pred.dtype), int(inter_parts))


@cached_jit(static_argnames=("parts",))
def _pair_collisions(pred, a, b, valid, radius, parts):
    n, k, p, _ = pred.shape
    mask = jnp.ones((a.shape[0], k, p), bool)  # predictions exist at every future frame
    hit = _collide(pred[a], pred[b], mask, radius, parts) & valid[:, None]  # [P, k]
    hit = hit.astype(jnp.int32)
    count = jnp.zeros((n, k), jnp.int32).at[a].add(hit).at[b].add(hit)
    return count > 0


def other_collisions(pred, others, others_mask, row, other, valid, *, person_radius: float = PERSON_RADIUS,
                     inter_parts: int = INTER_PARTS) -> jax.Array:
    """Col-II with the pairs given: pred [B, k, p, 2]; others [Q, p, 2], others_mask [Q, p]; row,
    other, valid [P] -> [B, k] bool (``collisions``' rule, pair by pair, gathered inside the jit)."""
    pred, others = as_float(pred), as_float(others)
    check_xy(pred, 4, "other_collisions pred", "[B, k, p, 2]")
    check_xy(others, 3, "other_collisions others", "[Q, p, 2]")
    mask = jnp.asarray(others_mask, bool)
    need(others.shape[1] == pred.shape[2] and mask.shape == others.shape[:2],
         f"other_collisions: others {tuple(others.shape)} / mask {tuple(mask.shape)} do not match pred "
         f"{tuple(pred.shape)}")
    row, other, valid = jnp.asarray(row, jnp.int32), jnp.asarray(other, jnp.int32), jnp.asarray(valid, bool)
    need(row.ndim == 1 and row.shape == other.shape == valid.shape,
         f"other_collisions: row {row.shape}, other {other.shape} and valid {valid.shape} must be [P]")
    need(int(inter_parts) >= 1, f"collisions: inter_parts must be >= 1, got {inter_parts}")
    dtype = jnp.result_type(pred, others)
    return _other_collisions(pred.astype(dtype), others.astype(dtype), mask, row, other, valid,
                             jnp.asarray(person_radius, dtype), int(inter_parts))


@cached_jit(static_argnames=("parts",))
def _other_collisions(pred, others, mask, row, other, valid, radius, parts):
    n, k, p, _ = pred.shape
    full = (row.shape[0], k, p)
    path = pred[row]  # [P, k, p, 2]
    oth = jnp.broadcast_to(others[other][:, None], full + (2,))
    hit = _collide(path, oth, jnp.broadcast_to(mask[other][:, None], full), radius, parts) & valid[:, None]
    return jnp.zeros((n, k), jnp.int32).at[row].add(hit.astype(jnp.int32)) > 0
