"""The paper's range search (mode ``fast``): two kernels over the same representative groups.

A query scores the members of group r whose key lies in ``[eta_r - delta, eta_r + delta]``
(and the representatives); the top-k of those is its answer.

``slab_kernel`` (default): the groups lie one after the other, each sorted by key (``Slabs``),
so a query's range is one contiguous slab; a chunk of similar queries scores the union of its
slabs tile by tile (one dense product per step), keeps a shortlist by the product formula,
re-scores it by explicit differences and orders it as ``gather_kernel`` does. A certificate
(float32 error bound ``C_MP (|q|^2 + max |a|^2)``) proves nothing left out beats the k-th;
queries it cannot cover are re-run through ``gather_kernel``.

``gather_kernel`` (for ``capacity`` and the replays): the windows laid end to end, nearest
representative first, into ``capacity`` slots per query, scored by explicit differences and
merged with ``lax.top_k``: ties by arrival (representatives by r, then members by their
group's rank, then position). A window cut by the capacity keeps the keys nearest ``eta_r``
and flags ``overflow``."""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pfmap_jax.executables import cached_jit
from pfmap_jax.matching.brute import finish, merge
from pfmap_jax.matching.similarity import res_direct

# |fl(|q|^2 + |a|^2 - 2 q.a) - |q - a|^2| <= C_MP (|q|^2 + |a|^2) for D <= 40 float32 terms:
# 2 gamma_D + 4 u ~ 5e-6 at D = 40 (Higham's bound, any order of summation, FMA or not)
C_MP = 6e-6


class Slabs(NamedTuple):
    """The members (representatives excluded) by (group, key, index) in one array; each group
    starts on a multiple of TF rows (nb blocks of TF rows in all, zero rows padding each
    group's last block, then one block of zero rows)."""

    desc: jax.Array  # [nb TF + TF, D] float32  padding rows zero
    aa: jax.Array  # [nb TF + TF] float32  |a|^2
    orig: jax.Array  # [nb TF + TF] int32  database index (-1: padding)
    start: jax.Array  # [R] int32  first row of group r (a multiple of TF)
    group_of: jax.Array  # [N] int32  group of each database structure (a representative: its own)
    pos_of: jax.Array  # [N] int32  position in its group's sorted keys (a representative: 0)
    amax: jax.Array  # [] float32  max |a|^2 over the members


def _windows(q, rep_desc, keys, sizes, delta):
    """eta [Bq, R] and the window [lo, hi) of every group (positions in its sorted keys)."""
    eta = res_direct(q[:, None, :], rep_desc[None])  # [Bq, R]

    def window(keys, size, e):  # keys [G], size [], e [Bq] -> lo, hi, mid [Bq]
        lo = jnp.searchsorted(keys, e - delta, side="left")
        hi = jnp.minimum(jnp.searchsorted(keys, e + delta, side="right"), size)
        mid = jnp.clip(jnp.searchsorted(keys, e, side="left"), lo, hi)
        return lo, jnp.maximum(hi, lo), mid

    lo, hi, mid = jax.vmap(window, in_axes=(0, 0, 1), out_axes=1)(keys, sizes, eta)  # [Bq, R]
    return eta, lo, hi, mid


@cached_jit(static_argnames=("k", "capacity", "slot_chunk"))
def gather_kernel(q, m, delta, *, k: int, capacity: int, slot_chunk: int):
    """Range search with gathered slots for q [Bq, D] (m: a ``Matcher``)."""
    Bq = q.shape[0]
    R, G = m.group_res.shape
    eta, lo, hi, mid = _windows(q, m.rep_desc, m.group_res, m.group_size, delta)
    perm = jnp.argsort(eta, axis=1)  # nearest representative first
    take = functools.partial(jnp.take_along_axis, indices=perm, axis=1)
    lo, hi, mid = take(lo), take(hi), take(mid)
    n = (hi - lo).astype(jnp.int32)  # [Bq, R]
    before = jnp.cumsum(n, axis=1) - n
    alloc = jnp.clip(capacity - before, 0, n)  # slots given to each window
    start = jnp.clip(mid - alloc // 2, lo, hi - alloc)  # keep the keys nearest eta
    cum = jnp.cumsum(alloc, axis=1)  # [Bq, R]
    total = cum[:, -1]  # [Bq]
    in_window = jnp.sum(n, axis=1)

    # the representatives are scored by eta itself
    kr = min(k, R)
    neg, ri = jax.lax.top_k(-eta, kr)
    best_d = jnp.full((Bq, k), jnp.inf, q.dtype).at[:, :kr].set(-neg)
    best_i = jnp.full((Bq, k), -1, jnp.int32).at[:, :kr].set(m.rep_idx[ri])

    jj = jnp.arange(slot_chunk, dtype=jnp.int32)
    slot_g = jax.vmap(functools.partial(jnp.searchsorted, side="right"))  # per query

    def cond(carry):
        c, _, _ = carry
        return (c * slot_chunk < jnp.max(total)) & (c * slot_chunk < capacity)

    def body(carry):
        c, bd, bi = carry
        j = jnp.broadcast_to(c * slot_chunk + jj[None, :], (Bq, slot_chunk))  # [Bq, S]
        valid = j < total[:, None]
        g = jnp.minimum(slot_g(cum, j), R - 1)  # position in the nearest-first order
        off = j - jnp.take_along_axis(cum - alloc, g, axis=1)
        r = jnp.take_along_axis(perm, g, axis=1)
        pos = jnp.clip(jnp.take_along_axis(start, g, axis=1) + off, 0, G - 1)
        idx = m.group_idx[r, pos]  # [Bq, S]
        d = jnp.where(valid, res_direct(q[:, None, :], m.desc[idx]), jnp.inf)
        bd, bi = merge(bd, bi, d, jnp.where(valid, idx, -1), k)
        return c + 1, bd, bi

    _, _, best_i = jax.lax.while_loop(cond, body, (jnp.int32(0), best_d, best_i))
    idx, res = finish(q, m.desc, best_i, k)
    return idx, res, R + total, in_window > capacity, R + in_window


def smallest(v, extra, K: int):
    """The K smallest values of each row of v [Bq, W], with the same columns of each ``extra``
    [Bq, W], by K passes of reductions (ties: the first column first)."""
    W = v.shape[1]
    col = jnp.arange(W, dtype=jnp.int32)[None]
    taken = jnp.zeros(v.shape, bool)
    vals, outs = [], [[] for _ in extra]
    for _ in range(K):
        least = jnp.min(jnp.where(taken, jnp.inf, v), axis=1)
        j = jnp.min(jnp.where(~taken & (v == least[:, None]), col, W), axis=1)
        hit = col == j[:, None]
        vals.append(least)
        for o, e in zip(outs, extra):
            o.append(jnp.sum(jnp.where(hit, e, 0), axis=1))
        taken |= hit
    return (jnp.stack(vals, axis=1), *(jnp.stack(o, axis=1) for o in outs))


def first_k(vals, keys, ids, k: int):
    """The first k entries of every row in the order (vals, *keys, column), by k passes of plain
    reductions (cheaper than a sort on CPU): ids [Bq, k] and the k-th value [Bq]."""
    n = vals.shape[1]
    col = jnp.arange(n, dtype=jnp.int32)[None]
    taken = jnp.zeros(vals.shape, bool)
    out, kth = [], None
    for _ in range(k):
        v = jnp.where(taken, jnp.inf, vals)
        kth = jnp.min(v, axis=1)
        cand = ~taken & (v == kth[:, None])
        for key in keys:
            least = jnp.min(jnp.where(cand, key, jnp.iinfo(jnp.int32).max), axis=1)
            cand &= key == least[:, None]
        j = jnp.min(jnp.where(cand, col, n), axis=1)  # the first column left
        hit = col == j[:, None]
        out.append(jnp.max(jnp.where(hit, ids, jnp.iinfo(jnp.int32).min), axis=1))
        taken |= hit
    return jnp.stack(out, axis=1), kth


def bucket_init(Bq: int, W: int, dtype=jnp.float32):
    """An empty bucket state: best value, its database index, second-best value [Bq, W]."""
    inf = jnp.full((Bq, W), jnp.inf, dtype)
    return inf, jnp.full((Bq, W), -1, jnp.int32), inf


def bucket_update(state, d, ids):
    """Fold d [Bq, S, W] (indices ids [S, W]) into the buckets: per query and bucket the least value
    so far, its index and the second least (every value left out is >= it)."""
    v1, i1, v2 = state
    a1 = jnp.min(d, axis=1)  # [Bq, W]
    at = d == a1[:, None, :]
    ai = jnp.max(jnp.where(at, ids[None], -1), axis=1)  # plain reductions: they vectorise
    a2 = jnp.where(jnp.sum(at, axis=1) > 1, a1, jnp.min(jnp.where(at, jnp.inf, d), axis=1))
    return jnp.minimum(v1, a1), jnp.where(a1 < v1, ai, i1), jnp.minimum(jnp.maximum(v1, a1), jnp.minimum(v2, a2))


@cached_jit(static_argnames=("k", "K2", "TF", "CT", "W"))
def slab_kernel(q, m, delta, *, k: int, K2: int, TF: int, CT: int, W: int):
    """Range search on contiguous slabs for q [Bq, D] (m: a ``Matcher``).

    Returns idx, res [Bq, k] (``gather_kernel``'s), scored [Bq], certified [Bq] (False: re-run
    through ``gather_kernel``) and the rows covered. Each step folds CT tiles into W buckets per
    query (``bucket_update``); the bucket winners are re-scored at the end."""
    s = m.slabs
    Bq = q.shape[0]
    R, G = m.group_res.shape
    qq = jnp.sum(q * q, axis=-1)
    eta, lo, hi, _ = _windows(q, m.rep_desc, m.group_res, m.group_size, delta)
    lo, hi = lo.astype(jnp.int32), hi.astype(jnp.int32)
    nonempty = hi > lo
    ulo = jnp.min(jnp.where(nonempty, lo, G), axis=0)  # [R] union of the chunk's windows
    uhi = jnp.max(jnp.where(nonempty, hi, 0), axis=0)
    ntile = jnp.where(uhi > ulo, (uhi - ulo + TF - 1) // TF, 0)
    cum = jnp.cumsum(ntile)
    total = cum[-1]

    def cond(c):
        return c[0] * CT < total

    def body(c):
        it, st = c
        j = it * CT + jnp.arange(CT)  # tile ids of this step
        ok = j < total
        r = jnp.minimum(jnp.searchsorted(cum, j, side="right"), R - 1)
        p0 = ulo[r] + (j - (cum[r] - ntile[r])) * TF  # first position of each tile in its group
        rows = jnp.where(ok[:, None], (s.start[r] + p0)[:, None] + jnp.arange(TF)[None], 0)  # [CT, TF]
        a = s.desc[rows].reshape(CT * TF, -1)
        p = p0[:, None] + jnp.arange(TF, dtype=jnp.int32)[None]  # [CT, TF]
        inr = (p[None] >= lo[:, r][..., None]) & (p[None] < hi[:, r][..., None]) & ok[None, :, None]
        d = qq[:, None] + s.aa[rows].reshape(-1)[None] - 2.0 * (q @ a.T)  # [Bq, CT TF]
        d = jnp.where(inr.reshape(Bq, -1), jnp.maximum(d, 0.0), jnp.inf).reshape(Bq, CT * TF // W, W)
        return it + 1, bucket_update(st, d, s.orig[rows].reshape(-1, W))

    _, (v1, i1, v2) = jax.lax.while_loop(cond, body, (jnp.int32(0), bucket_init(Bq, W, q.dtype)))

    # the K2 bucket winners of least product value, re-scored by explicit differences and
    # ordered with the representatives by gather_kernel's rule
    small, i1s, v2s = smallest(v1, (i1, v2), K2)  # [Bq, K2]
    ok = i1s >= 0
    safe = jnp.maximum(i1s, 0)
    vs = jnp.where(ok, res_direct(q[:, None, :], m.desc[safe]), jnp.inf)  # [Bq, K2]
    before = eta[:, None, :] < eta[:, :, None]  # [Bq, r, r'] rep r' is nearer than rep r
    tie = (eta[:, None, :] == eta[:, :, None]) & (jnp.arange(R)[None, :] < jnp.arange(R)[:, None])[None]
    rank = jnp.sum(before | tie, axis=2).astype(jnp.int32)  # [Bq, R] group r's place, nearest first
    vals = jnp.concatenate([eta, vs], axis=1)  # [Bq, R + K2]
    ids = jnp.concatenate([jnp.broadcast_to(m.rep_idx, (Bq, R)), jnp.where(ok, i1s, -1)], axis=1)
    cls = jnp.concatenate([jnp.zeros((Bq, R), jnp.int32), jnp.ones((Bq, K2), jnp.int32)], axis=1)
    key1 = jnp.concatenate([jnp.broadcast_to(jnp.arange(R, dtype=jnp.int32), (Bq, R)),
                            jnp.take_along_axis(rank, s.group_of[safe], axis=1)], axis=1)
    key2 = jnp.concatenate([jnp.zeros((Bq, R), jnp.int32), s.pos_of[safe]], axis=1)
    best_i, kth = first_k(vals, (cls, key1, key2), ids, k)
    # certificate: a candidate not re-scored lost its bucket (its product value is >= the
    # bucket's second value) or sits in a bucket not picked (>= the K2-th winner's value)
    left = jnp.minimum(small[:, -1], jnp.min(v2s, axis=1))  # [Bq]
    low = jnp.sqrt(jnp.maximum(left - C_MP * (qq + s.amax), 0.0)) * (1.0 - 1e-5)
    certified = low > kth
    idx, res = finish(q, m.desc, best_i, k)
    return idx, res, R + jnp.sum(hi - lo, axis=1), certified, total * TF
