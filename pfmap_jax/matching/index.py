"""Top-k matching of query structures against the database (section 3.1.1).

Two jitted paths, both returning the k most similar structures under ``similarity.Res``:

``exact``  brute force, in fixed-size chunks of the database (``lax.scan`` with a
           ``lax.top_k`` merge) and of the queries (a host loop), so a [B, N] matrix is
           never held whole; Res by the matrix product ``|q|^2 + |a|^2 - 2 q.a``, the
           k winners re-scored by explicit differences (float32 cancellation).
``fast``   the paper's representative trees. ``m`` representatives (default 28) chosen
           by farthest-point sampling (**Reading** of "differ considerably"; the first is
           the structure farthest from the database mean, so the choice does not depend
           on the order of the database). Every other structure joins the group of its
           most similar representative; each group is sorted by Res to its representative
           (a sorted array + ``jnp.searchsorted`` is the array form of the balanced search
           tree). A query computes ``eta_r = Res(Q, rep_r)`` for every r (the
           representatives are thereby scored too) and scores exactly the structures of
           group r whose key lies in ``[eta_r - delta, eta_r + delta]``.

Because Res is a metric, ``|Res(A, rep) - eta_r| <= Res(Q, A)``: every structure within
``delta`` of the query is scored, so the fast path returns the exact top-k whenever the
k-th best Res is <= delta (and delta = inf reproduces brute force).

Static capacity: the per-group windows are laid end to end, nearest representative
first, into one budget of ``capacity`` candidate slots per query (masked beyond the
query's own total). One budget shared by the groups rather than one capacity per group,
because the groups are very unequal (farthest-point representatives include outliers
with tiny groups) and a per-group capacity would have to be the largest group's window,
R times over. A window that does not fit is cut to the slots left, keeping the
structures whose key is nearest ``eta_r``; such a query is flagged in ``overflow``.
``capacity=None`` means N (never truncated). The slot loop is a ``lax.while_loop`` over
chunks of slots that stops at the largest total in the query chunk, so the work follows
the windows actually found, not the capacity.

``scored`` counts the structures whose Res was computed for a query: m representatives
plus the windows' members (figure 12's "search times").
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.matching.similarity import res_direct, res_matrix, sq_dist

MATCH_MODES = ("fast", "exact")


class Matcher(NamedTuple):
    """Index over a database's descriptors (JAX arrays; R representatives, G = largest group)."""

    desc: jax.Array  # [N, D] float32
    rep_idx: jax.Array  # [R] int32  database index of each representative
    rep_desc: jax.Array  # [R, D]
    group_idx: jax.Array  # [R, G] int32  members of group r sorted by Res to rep r (0-padded)
    group_res: jax.Array  # [R, G] float32  their Res to rep r, ascending (+inf padded)
    group_size: jax.Array  # [R] int32  members (representative excluded)

    @property
    def size(self) -> int:
        return int(self.desc.shape[0])

    @property
    def n_reps(self) -> int:
        return int(self.rep_idx.shape[0])


class MatchResult(NamedTuple):
    """Top-k per query (best first); index -1 / Res inf where fewer than k exist."""

    idx: np.ndarray  # [B, k] int  database indices
    res: np.ndarray  # [B, k] float  Res (metres)
    scored: np.ndarray  # [B] int  structures whose Res was computed
    overflow: np.ndarray  # [B] bool  a window was truncated to fit the capacity
    in_window: np.ndarray  # [B] int  structures in the windows before truncation (+ reps)


# ----------------------------------------------------------------------------- index


@functools.partial(jax.jit, static_argnames="m")
def farthest_point_sampling(desc, *, m: int):
    """m mutually distant structures: desc [N, D] -> indices [m] (m <= N).

    Starts from the structure farthest from the mean; each next one maximises the Res to
    the nearest already chosen. Chosen ones are marked so none is picked twice, even
    among duplicates.
    """
    first = jnp.argmax(res_direct(desc, desc.mean(axis=0)))
    mind = res_direct(desc, desc[first]).at[first].set(-1.0)  # [N]
    idx = jnp.zeros(m, jnp.int32).at[0].set(first)

    def body(i, carry):
        idx, mind = carry
        nxt = jnp.argmax(mind)
        mind = jnp.minimum(mind, res_direct(desc, desc[nxt])).at[nxt].set(-1.0)
        return idx.at[i].set(nxt), mind

    idx, _ = jax.lax.fori_loop(1, m, body, (idx, mind))
    return idx


@jax.jit
def _assign(desc, rep_idx):
    """Nearest representative of every structure and the Res to it: [N], [N]."""
    rep_desc = desc[rep_idx]
    group = jnp.argmin(sq_dist(desc, rep_desc), axis=1)  # [N]
    group = group.at[rep_idx].set(jnp.arange(rep_idx.shape[0]))  # a rep heads its own group
    res = res_direct(desc, rep_desc[group])
    return group.astype(jnp.int32), res


def build_matcher(desc, n_reps: int = 28) -> Matcher:
    """Representatives, groups and sorted keys for descriptors [N, D] (preprocessing).

    The farthest-point sampling and the assignment are jitted; packing the groups into
    padded [R, G] arrays is host-side (G, the largest group, fixes a shape).
    """
    desc = jnp.asarray(desc, jnp.float32)
    N = int(desc.shape[0])
    if N == 0:
        raise DataError("cannot index an empty database")
    R = max(1, min(int(n_reps), N))
    rep_idx = farthest_point_sampling(desc, m=R)
    group, res = _assign(desc, rep_idx)
    group, res, rep_np = np.asarray(group), np.asarray(res), np.asarray(rep_idx)
    member = np.ones(N, bool)
    member[rep_np] = False
    ids = np.flatnonzero(member)
    order = ids[np.lexsort((ids, res[ids], group[ids]))]  # by group, then key, then index
    sizes = np.bincount(group[order], minlength=R)
    G = max(1, int(sizes.max()))
    g_idx = np.zeros((R, G), np.int32)
    g_res = np.full((R, G), np.inf, np.float32)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for r in range(R):
        sl = order[starts[r] : starts[r] + sizes[r]]
        g_idx[r, : len(sl)] = sl
        g_res[r, : len(sl)] = res[sl]
    return Matcher(
        desc=desc,
        rep_idx=rep_idx.astype(jnp.int32),
        rep_desc=desc[rep_idx],
        group_idx=jnp.asarray(g_idx),
        group_res=jnp.asarray(g_res),
        group_size=jnp.asarray(sizes.astype(np.int32)),
    )


# ----------------------------------------------------------------------------- kernels


def _merge(best_d, best_i, d, i, k):
    """Keep the k smallest of (best, new): [Bq, k] + [Bq, c] -> [Bq, k]."""
    cat_d = jnp.concatenate([best_d, d], axis=1)
    cat_i = jnp.concatenate([best_i, i], axis=1)
    neg, sel = jax.lax.top_k(-cat_d, k)
    return -neg, jnp.take_along_axis(cat_i, sel, axis=1)


def _finish(q, desc, best_i, k):
    """Re-score the winners by explicit differences and sort them: -> idx, res [Bq, k]."""
    ok = best_i >= 0
    res = jnp.where(ok, res_direct(q[:, None, :], desc[jnp.maximum(best_i, 0)]), jnp.inf)
    order = jnp.argsort(res, axis=1, stable=True)
    return jnp.take_along_axis(best_i, order, axis=1), jnp.take_along_axis(res, order, axis=1)


@functools.partial(jax.jit, static_argnames=("k", "db_chunk"))
def _exact_kernel(q, desc, *, k: int, db_chunk: int):
    """Brute-force top-k of q [Bq, D] over desc [N, D], scanning chunks of db_chunk."""
    N, D = desc.shape
    C = -(-N // db_chunk)
    a = jnp.pad(desc, ((0, C * db_chunk - N), (0, 0))).reshape(C, db_chunk, D)
    ok = (jnp.arange(C * db_chunk) < N).reshape(C, db_chunk)
    qq = jnp.sum(q * q, axis=-1)
    kc = min(k, db_chunk)

    def step(carry, xs):
        a_c, ok_c, base = xs
        d = qq[:, None] + jnp.sum(a_c * a_c, axis=-1)[None] - 2.0 * (q @ a_c.T)  # [Bq, c]
        d = jnp.where(ok_c[None], jnp.maximum(d, 0.0), jnp.inf)
        neg, ii = jax.lax.top_k(-d, kc)
        ii = jnp.where(jnp.isfinite(neg), ii + base, -1)
        return _merge(*carry, -neg, ii, k), None

    Bq = q.shape[0]
    init = (jnp.full((Bq, k), jnp.inf, q.dtype), jnp.full((Bq, k), -1, jnp.int32))
    (_, best_i), _ = jax.lax.scan(step, init, (a, ok, jnp.arange(C, dtype=jnp.int32) * db_chunk))
    return _finish(q, desc, best_i, k)


@functools.partial(jax.jit, static_argnames=("k", "capacity", "slot_chunk"))
def _fast_kernel(q, m: Matcher, delta, *, k: int, capacity: int, slot_chunk: int):
    """Range search in the representative groups for q [Bq, D]."""
    Bq = q.shape[0]
    R, G = m.group_res.shape
    eta = res_direct(q[:, None, :], m.rep_desc[None])  # [Bq, R]

    def window(keys, size, e):  # keys [G], size [], e [Bq] -> lo, hi, mid [Bq]
        lo = jnp.searchsorted(keys, e - delta, side="left")
        hi = jnp.minimum(jnp.searchsorted(keys, e + delta, side="right"), size)
        mid = jnp.clip(jnp.searchsorted(keys, e, side="left"), lo, hi)
        return lo, jnp.maximum(hi, lo), mid

    lo, hi, mid = jax.vmap(window, in_axes=(0, 0, 1), out_axes=1)(m.group_res, m.group_size, eta)  # [Bq, R]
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
        bd, bi = _merge(bd, bi, d, jnp.where(valid, idx, -1), k)
        return c + 1, bd, bi

    _, _, best_i = jax.lax.while_loop(cond, body, (jnp.int32(0), best_d, best_i))
    idx, res = _finish(q, m.desc, best_i, k)
    return idx, res, R + total, in_window > capacity, R + in_window


# ----------------------------------------------------------------------------- API


def match(
    matcher: Matcher,
    query_desc,
    k: int = 3,
    mode: str = "fast",
    *,
    delta: float = 2.0,
    capacity: int | None = None,
    query_chunk: int = 128,
    db_chunk: int = 4096,
    slot_chunk: int = 512,
) -> MatchResult:
    """Top-k structures for each query descriptor [B, D] (host loop over query chunks).

    ``mode="exact"``: brute force (``scored`` = N, never overflows). ``mode="fast"``:
    representative trees with window half-width ``delta`` (metres of Res) and at most
    ``capacity`` window members scored per query (None: N).
    """
    check_choice("mode", mode, MATCH_MODES)
    q_all = np.asarray(query_desc, np.float32)
    B, N = q_all.shape[0], matcher.size
    if q_all.ndim != 2 or q_all.shape[1] != matcher.desc.shape[1]:
        raise DataError(f"query descriptors must be [B, {matcher.desc.shape[1]}], got {q_all.shape}")
    cap = N if capacity is None else max(0, min(int(capacity), N))
    delta = jnp.float32(delta)
    order = np.arange(B)
    if mode == "fast" and B > query_chunk:
        # a chunk's slot loop runs to its largest window total: chunk queries that share
        # their nearest representative (and similar eta) so the totals within a chunk agree
        eta = np.asarray(res_matrix(jnp.asarray(q_all), matcher.rep_desc))  # [B, R]
        near = eta.argmin(axis=1)
        order = np.lexsort((eta[np.arange(B), near], near))
    q_sorted = q_all[order]
    outs = []
    for s in range(0, B, query_chunk):
        q = q_sorted[s : s + query_chunk]
        nb = q.shape[0]
        if nb < query_chunk:  # fixed shapes: one compilation
            q = np.concatenate([q, np.repeat(q[-1:], query_chunk - nb, axis=0)])
        q = jnp.asarray(q)
        if mode == "exact":
            idx, res = _exact_kernel(q, matcher.desc, k=k, db_chunk=min(db_chunk, N))
            o = (idx, res, np.full(query_chunk, N), np.zeros(query_chunk, bool), np.full(query_chunk, N))
        else:
            o = _fast_kernel(q, matcher, delta, k=k, capacity=cap, slot_chunk=min(slot_chunk, max(cap, 1)))
        outs.append([np.asarray(x)[:nb] for x in o])
    if not outs:
        z = np.zeros((0, k))
        return MatchResult(z.astype(int), z, np.zeros(0, int), np.zeros(0, bool), np.zeros(0, int))
    inv = np.empty(B, np.int64)
    inv[order] = np.arange(B)
    idx, res, scored, over, inw = (np.concatenate(parts)[inv] for parts in zip(*outs))
    return MatchResult(idx.astype(np.int64), res.astype(np.float64), scored.astype(np.int64), over, inw.astype(np.int64))
