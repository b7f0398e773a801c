"""Top-k matching against the database (section 3.1.1): the index (``Matcher``, ``build_matcher``)
and ``match``. Modes:

``exact``  brute force (``brute``).
``fast``   the paper's representative trees (``ranges``): ``m`` representatives by
           farthest-point sampling (the first farthest from the database mean); every other
           structure joins its most similar representative's group, sorted by Res to it (a
           sorted array + ``searchsorted`` is the array form of the search tree). A query
           scores the members of group r whose key lies in ``[eta_r - delta, eta_r + delta]``;
           Res is a metric, so the answer is exact whenever the k-th best Res is <= delta.
``fast_slab`` ``fast``'s slab kernel without the replays that make ``fast`` the gathered
           kernel's answer bit for bit (recall measured, results/bench.md).
``exact_pruned`` ``exact``'s answer with certified LAESA pruning (``pruned``).

``scored`` counts the structures whose Res was computed for a query (figure 12's work)."""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.matching import brute, pruned, ranges
from pfmap_jax.matching.pruned import Blocks
from pfmap_jax.matching.ranges import Slabs
from pfmap_jax.matching.similarity import res_direct, res_matrix, sq_dist
from pfmap_jax.threads import run_split

MATCH_MODES = ("fast", "exact", "exact_pruned", "fast_slab")
TILE = 128  # rows per slab tile of the fast path (ranges.slab_kernel)
REPLAY_TILES = 4  # tiles per step of the second try, one bucket per row of a step
# queries per call of the second try and of the last resort (the gathered kernel over whole
# windows): each loops to the largest window of its chunk, and the few queries that reach
# them (about 2% and 0.4% at univ) fill small chunks better than ones of query_chunk rows
# (measured at batch 4096: the two took a third of the matching time with 128 rows)
REPLAY_CHUNK = (32, 16)
# exact_pruned: best values kept per query (the certificate needs more than k), blocks per
# product, candidate blocks bounded per step, distinct home blocks of a query chunk
PRUNED = dict(list_len=8, blocks_per_step=8, bound_batch=32, home_blocks=8)


class Matcher(NamedTuple):
    """Index over a database's descriptors (JAX arrays; R representatives, G = largest group)."""

    desc: jax.Array  # [N, D] float32
    rep_idx: jax.Array  # [R] int32  database index of each representative
    rep_desc: jax.Array  # [R, D]
    group_idx: jax.Array  # [R, G] int32  members of group r sorted by Res to rep r (0-padded)
    group_res: jax.Array  # [R, G] float32  their Res to rep r, ascending (+inf padded)
    group_size: jax.Array  # [R] int32  members (representative excluded)
    slabs: Slabs  # the same groups laid out one after the other (fast path)
    blocks: Blocks  # LAESA bounds of the slab layout's blocks of TILE rows (exact_pruned)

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
    computed: np.ndarray  # [B] int  distances the kernel computed for the query (chunk-shared tiles included)
    replayed: np.ndarray  # [B] bool  re-run through another kernel to settle its answer exactly


@cached_jit(static_argnames="m")
def farthest_point_sampling(desc, *, m: int):
    """m mutually distant structures: desc [N, D] -> indices [m] (m <= N), from the one farthest
    from the mean, each next maximising the Res to the nearest chosen (none chosen twice)."""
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


@cached_jit
def _assign(desc, rep_idx):
    """Nearest representative of every structure and the Res to it: [N], [N]."""
    rep_desc = desc[rep_idx]
    group = jnp.argmin(sq_dist(desc, rep_desc), axis=1)  # [N]
    group = group.at[rep_idx].set(jnp.arange(rep_idx.shape[0]))  # a rep heads its own group
    res = res_direct(desc, rep_desc[group])
    return group.astype(jnp.int32), res


def _slabs(desc, order, sizes, rep_np, N: int):
    """The members by (group, key, index) in one array, each group starting on a multiple of
    TILE rows (the blocks of ``pruned``), TILE zero rows after the last: (Slabs, rows [nb TILE + TILE])."""
    R = len(sizes)
    M = len(order)
    nblk = -(-sizes // TILE)
    starts = (np.concatenate([[0], np.cumsum(nblk)[:-1]]) * TILE).astype(np.int64)
    mstart = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    gr = np.repeat(np.arange(R), sizes)
    pos = np.arange(M) - mstart[gr]
    rows = np.full(int(nblk.sum()) * TILE + TILE, -1, np.int64)  # database index of each row
    rows[starts[gr] + pos] = order
    real = jnp.asarray(rows >= 0)
    pdesc = jnp.where(real[:, None], desc[jnp.asarray(np.maximum(rows, 0), jnp.int32)], 0.0)
    aa = jnp.sum(pdesc * pdesc, axis=-1)
    group_of = np.zeros(N, np.int32)
    pos_of = np.zeros(N, np.int32)
    group_of[rep_np] = np.arange(R)
    group_of[order] = gr
    pos_of[order] = pos
    amax = float(np.max(np.asarray(aa), initial=0.0)) * (1 + 1e-6)
    slabs = Slabs(desc=pdesc, aa=aa, orig=jnp.asarray(rows.astype(np.int32)), start=jnp.asarray(starts.astype(np.int32)),
                  group_of=jnp.asarray(group_of), pos_of=jnp.asarray(pos_of), amax=jnp.float32(amax))
    return slabs, rows, starts


def build_matcher(desc, n_reps: int = 28) -> Matcher:
    """Representatives, groups and sorted keys for descriptors [N, D]; the sampling and assignment
    jitted, the padded [R, G] packing and the slab layout host-side."""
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
    slabs, rows, starts = _slabs(desc, order, sizes, rep_np, N)
    rep_desc = desc[rep_idx]
    return Matcher(
        desc=desc,
        rep_idx=rep_idx.astype(jnp.int32),
        rep_desc=rep_desc,
        group_idx=jnp.asarray(g_idx),
        group_res=jnp.asarray(g_res),
        group_size=jnp.asarray(sizes.astype(np.int32)),
        slabs=slabs,
        blocks=pruned.build_blocks(desc, rep_desc, rows, starts, sizes, TILE),
    )


def _chunks(q_sorted, query_chunk: int):
    """Fixed-shape chunks (the last padded by repeating its last row): (start, n, chunk)."""
    for s in range(0, q_sorted.shape[0], query_chunk):
        q = q_sorted[s : s + query_chunk]
        nb = q.shape[0]
        if nb < query_chunk:  # fixed shapes: one compilation
            q = np.concatenate([q, np.repeat(q[-1:], query_chunk - nb, axis=0)])
        yield s, nb, jnp.asarray(q)


def _run(kernel, q_sorted, query_chunk: int):
    """``kernel`` over fixed-shape chunks of q_sorted [B, D]: outputs concatenated, cut to B.

    One contiguous run of chunks per CPU, each from its own thread (``threads.run_split``: 1.6x on
    2 cores, results/bench.md), every chunk dispatched before any result is read; each chunk is
    the same compiled call, so the answer does not depend on the threads."""
    def work(run):
        pending = [(nb, kernel(q)) for nb, q in run]
        return [[np.asarray(x)[:nb] if np.ndim(x) else np.full(nb, np.asarray(x)) for x in o] for nb, o in pending]

    outs = run_split([(nb, q) for _, nb, q in _chunks(q_sorted, query_chunk)], work)
    return [np.concatenate(parts) for parts in zip(*outs)]


def _gather(matcher, q, k, delta, cap, query_chunk, slot_chunk):
    """``ranges.gather_kernel`` over q [n, D] in order: idx, res, scored, overflow, in_window."""
    return _run(lambda qc: ranges.gather_kernel(qc, matcher, delta, k=k, capacity=cap,
                                                slot_chunk=min(slot_chunk, max(cap, 1))), q, query_chunk)


def _finish(matcher, q, top, k, query_chunk):
    """Brute force's re-scoring (``brute.finish``) of the k-sets top [n, k] of queries q [n, D]
    on chunks of query_chunk rows, the shape every kernel re-scores on (the float rounding of
    the re-scored Res depends on it; -1: none, re-scored inf): -> idx, res [n, k]."""
    top = np.asarray(top, np.int32)
    n = q.shape[0]
    idx, res = np.empty((n, k), np.int32), np.empty((n, k), np.float32)
    for s0, nb, qc in _chunks(q, query_chunk):
        t = top[s0 : s0 + nb]
        t = np.concatenate([t, np.repeat(t[-1:], query_chunk - nb, axis=0)])
        i, r = brute.finish_jit(qc, matcher.desc, jnp.asarray(t), k=k)
        idx[s0 : s0 + nb], res[s0 : s0 + nb] = np.asarray(i)[:nb], np.asarray(r)[:nb]
    return idx, res


def _pruned(matcher, q_all, order, k, query_chunk, db_chunk, cfg):
    """``pruned.pruned_kernel`` over q_all[order], then brute force's re-scoring, the certificate and
    brute force for the unproved queries, on brute force's chunks. Returns idx, res, scored,
    replayed [B] in the order of q_all[order]."""
    K2 = max(cfg["list_len"], k + 1)
    kern = functools.partial(pruned.pruned_kernel, m=matcher, k=k, K2=K2, T=TILE, S=cfg["blocks_per_step"],
                             CB=cfg["bound_batch"], H=cfg["home_blocks"])
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    bd, bi, thr, am, nsc = (x[inv] for x in _run(kern, q_all[order], query_chunk))  # the queries' own order
    idx, res = _finish(matcher, q_all, bi[:, :k], k, query_chunk)
    ok = pruned.certify(np.asarray(matcher.desc), np.asarray(matcher.rep_idx), q_all, bd, bi, thr, am, res, k)
    bad = np.flatnonzero(~ok)
    if bad.size:
        N = matcher.size
        r = _run(lambda qc: brute.exact_kernel(qc, matcher.desc, k=k, db_chunk=min(db_chunk, N)), q_all[bad], query_chunk)
        idx[bad], res[bad] = r
    scored = np.minimum(matcher.n_reps + TILE * nsc.astype(np.int64), matcher.size)  # reps + the chunk's blocks
    return idx[order], res[order], scored[order], ~ok[order]


def _slab(matcher, q_sorted, k, delta, mode, query_chunk, slot_chunk, shortlist, tiles_per_step, buckets):
    """``fast``/``fast_slab`` on q_sorted [B, D]: the slab kernel as asked, then (``fast``, for the
    queries its certificate did not cover) with one bucket per row of a step, then the gathered
    kernel. Returns idx, res, scored, computed, replayed [B]."""
    B, N = len(q_sorted), matcher.size
    replayed = np.zeros(B, bool)
    W, CT = int(buckets), int(tiles_per_step)
    if W < TILE or W % TILE or (CT * TILE) % W:
        raise DataError(f"buckets must be a multiple of {TILE} dividing {TILE} x tiles_per_step, got {W}")
    tiers = [(W, int(shortlist), CT), (REPLAY_TILES * TILE, 2 * int(shortlist), REPLAY_TILES)]
    if mode == "fast_slab":  # the first tier's answer, certified or not
        tiers = tiers[:1]
    todo = np.arange(B)
    for t, (W, K2, CT) in enumerate(tiers):
        K2 = min(max(K2, k), W)
        o = _run(lambda qc: ranges.slab_kernel(qc, matcher, delta, k=k, K2=K2, TF=TILE, CT=CT, W=W),
                 q_sorted[todo], query_chunk if t == 0 else min(query_chunk, REPLAY_CHUNK[0]))
        if t == 0:
            idx, res, scored, _, computed = o
            computed = computed + matcher.n_reps
        else:
            idx[todo], res[todo] = o[0], o[1]
            computed[todo] += o[4] + matcher.n_reps
            replayed[todo] = True
        todo = todo[~o[3]] if mode == "fast" else todo[:0]
        if not todo.size:
            break
    if todo.size:  # still not covered: the gathered kernel decides
        replayed[todo] = True
        r = _gather(matcher, q_sorted[todo], k, delta, N, min(query_chunk, REPLAY_CHUNK[1]), slot_chunk)
        idx[todo], res[todo] = r[0], r[1]
        computed[todo] += r[2]
    if replayed.any():  # replays ran on smaller chunks: re-score on query_chunk rows, as the first try
        rp = np.flatnonzero(replayed)
        idx[rp], res[rp] = _finish(matcher, q_sorted[rp], idx[rp], k, query_chunk)
    return idx, res, scored, computed, replayed


def match(matcher: Matcher, query_desc, k: int = 3, mode: str = "fast", *, delta: float = 2.0,
          capacity: int | None = None, query_chunk: int = 128, db_chunk: int = 4096, slot_chunk: int = 512,
          shortlist: int = 8, tiles_per_step: int = 4, buckets: int = 128) -> MatchResult:
    """Top-k structures for each query descriptor [B, D] (host loop over query chunks).

    Args:
      mode: see the module docstring (``check_choice`` against ``MATCH_MODES``).
      delta: ``fast``'s window half-width (Res); capacity: most window members scored per query
        (None: N, the slab layout; else the gathered-slot kernel).
      shortlist, tiles_per_step, buckets: size the slab kernel; never change the answer.
    Returns a ``MatchResult`` (idx, res [B, k], scored [B], ...)."""
    check_choice("mode", mode, MATCH_MODES)
    q_all = np.asarray(query_desc, np.float32)
    B, N = q_all.shape[0], matcher.size
    if q_all.ndim != 2 or q_all.shape[1] != matcher.desc.shape[1]:
        raise DataError(f"query descriptors must be [B, {matcher.desc.shape[1]}], got {q_all.shape}")
    if B == 0:
        z = np.zeros((0, k))
        e = np.zeros(0, np.int64)
        return MatchResult(z.astype(np.int64), z, e, np.zeros(0, bool), e, e, np.zeros(0, bool))
    cap = N if capacity is None else max(0, min(int(capacity), N))
    delta = jnp.float32(delta)
    order = np.arange(B)
    if mode != "exact" and B > query_chunk:
        # a chunk's work follows the union of its windows: chunk queries that share their
        # nearest representative (and similar eta) so the windows within a chunk agree
        eta = np.asarray(res_matrix(jnp.asarray(q_all), matcher.rep_desc))  # [B, R]
        near = eta.argmin(axis=1)
        order = np.lexsort((eta[np.arange(B), near], near))
    q_sorted = q_all[order]
    replayed = np.zeros(B, bool)
    if mode == "exact":
        idx, res = _run(lambda qc: brute.exact_kernel(qc, matcher.desc, k=k, db_chunk=min(db_chunk, N)),
                        q_sorted, query_chunk)
        scored = computed = np.full(B, N, np.int64)
        over, inw = np.zeros(B, bool), scored
    elif mode == "exact_pruned":
        idx, res, scored, replayed = _pruned(matcher, q_all, order, k, query_chunk, db_chunk, PRUNED)
        computed = scored
        over, inw = np.zeros(B, bool), scored
    elif capacity is not None:
        idx, res, scored, over, inw = _gather(matcher, q_sorted, k, delta, cap, query_chunk, slot_chunk)
        computed = scored
    else:
        idx, res, scored, computed, replayed = _slab(matcher, q_sorted, k, delta, mode, query_chunk, slot_chunk,
                                                     shortlist, tiles_per_step, buckets)
        over, inw = np.zeros(B, bool), scored
    inv = np.empty(B, np.int64)
    inv[order] = np.arange(B)
    return MatchResult(idx[inv].astype(np.int64), res[inv].astype(np.float64), scored[inv].astype(np.int64),
                       over[inv], inw[inv].astype(np.int64), computed[inv].astype(np.int64), replayed[inv])
