"""Brute force's top-k, pruned by the triangle inequality (mode ``exact_pruned``).

The slab layout (``ranges.Slabs``) is cut into blocks of T rows; each block carries, per
representative r, the range [min_r, max_r] of Res(A, rep_r) over its rows (``Blocks``). Res
is a metric, so ``Res(Q, A) >= max_r dist(eta_r, [min_r, max_r])`` for every A of a block
(LAESA at block granularity). A chunk of similar queries scores the representatives and its
home blocks, then the blocks of the own-pivot shell whose bound beats the threshold, least
bound first, S at a time.

Exactness: brute force's float32 choice among near-ties depends on its shapes, so
``certify`` proves per query, with ``|d_mp - d^2| <= C_BF (|q|^2 + |a|^2)``, that brute
force's k-set (and the order it hands its re-scoring) is the one found; the rest are re-run
through brute force (``replayed``), so ``idx`` and ``res`` equal ``match(mode="exact")``'s."""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.executables import cached_jit
from pfmap_jax.matching.brute import merge
from pfmap_jax.matching.similarity import res_direct

# |fl(|q|^2 + |a|^2 - 2 q.a) - d^2| <= C_BF (|q|^2 + |a|^2) for D <= 40 float32 terms
# (2 gamma_D + u, Higham's bound for any order of summation; with slack)
C_BF = 6e-6


class Blocks(NamedTuple):
    """LAESA bounds of the slab layout's blocks (nb real blocks; block nb is the padding)."""

    bmin: jax.Array  # [nb + 1, R] float32  min over the block of Res(A, rep_r) (1e30: none)
    bmax: jax.Array  # [nb + 1, R] float32  max (1e30: none)
    baamax: jax.Array  # [nb + 1] float32  max |a|^2 in the block
    gb0: jax.Array  # [R] int32  first block of group r
    gnb: jax.Array  # [R] int32  blocks of group r
    gbkmin: jax.Array  # [R, GB] float32  min key of each block of group r (+inf padded)
    gbkmax: jax.Array  # [R, GB] float32  max key (+inf padded)
    amax: jax.Array  # [] float32  max |a|^2 over the database, rounded up


@cached_jit
def _pivot_chunk(desc, reps):
    return res_direct(desc[:, None, :], reps[None])  # [n, R]


def pivot_table(desc, reps, chunk: int = 8192) -> np.ndarray:
    """Res of every structure to every representative: [N, D], [R, D] -> [N, R] (host)."""
    N = desc.shape[0]
    out = np.empty((N, reps.shape[0]), np.float32)
    for s in range(0, N, chunk):
        part = desc[s : s + chunk]
        n = part.shape[0]
        if n < chunk:  # one compilation
            part = jnp.concatenate([part, jnp.zeros((chunk - n, part.shape[1]), part.dtype)])
        out[s : s + n] = np.asarray(_pivot_chunk(part, reps))[:n]
    return out


def build_blocks(desc, rep_desc, rows, gstart, sizes, T: int) -> Blocks:
    """Block bounds of a slab layout: rows [nb T + T] database index of each row (-1: none),
    gstart [R] first row of each group (multiples of T), sizes [R] members per group."""
    R = len(sizes)
    nb = len(rows) // T - 1
    piv = pivot_table(desc, rep_desc)  # [N, R]
    real = rows[: nb * T] >= 0
    ppiv = np.full((nb * T, R), np.nan, np.float32)
    ppiv[real] = piv[rows[: nb * T][real]]
    blocks = ppiv.reshape(nb, T, R)
    ok = ~np.isnan(blocks)
    bmin = np.concatenate([np.where(ok, blocks, np.inf).min(axis=1), np.full((1, R), 1e30, np.float32)])
    bmax = np.concatenate([np.where(ok, blocks, -np.inf).max(axis=1), np.full((1, R), 1e30, np.float32)])
    d64 = np.asarray(desc, np.float64)
    aa64 = np.einsum("nd,nd->n", d64, d64)
    baa = np.zeros(nb + 1)
    baa[:nb] = np.where(real, aa64[np.maximum(rows[: nb * T], 0)], 0.0).reshape(nb, T).max(axis=1)
    gnb = -(-np.asarray(sizes) // T)
    gb0 = np.asarray(gstart) // T
    GB = max(1, int(gnb.max()))
    gbkmin = np.full((R, GB), np.inf, np.float32)
    gbkmax = np.full((R, GB), np.inf, np.float32)
    for r in range(R):
        b = np.arange(gb0[r], gb0[r] + gnb[r])
        gbkmin[r, : gnb[r]] = bmin[b, r]
        gbkmax[r, : gnb[r]] = bmax[b, r]
    amax = np.nextafter(np.float32(aa64.max(initial=0.0) * (1 + 1e-6)), np.float32(np.inf))
    i32 = lambda a: jnp.asarray(np.asarray(a).astype(np.int32))  # noqa: E731
    f32 = lambda a: jnp.asarray(np.asarray(a).astype(np.float32))  # noqa: E731
    return Blocks(bmin=f32(bmin), bmax=f32(bmax), baamax=f32(baa * (1 + 1e-6)), gb0=i32(gb0), gnb=i32(gnb),
                  gbkmin=f32(gbkmin), gbkmax=f32(gbkmax), amax=jnp.float32(amax))


def _seed(vals, idx, n):
    """The n smallest of vals [Bq, R] (indices idx [R]), padded with inf / -1 to n."""
    m = min(n, vals.shape[1])
    neg, sel = jax.lax.top_k(-vals, m)
    d, i = -neg, idx[sel]
    pad = ((0, 0), (0, n - m))
    return jnp.pad(d, pad, constant_values=jnp.inf), jnp.pad(i, pad, constant_values=-1)


def _topk(d, ids, K, g: int = 8):
    """The K smallest of each row of d [Bq, n] in two stages (minimum of each g columns, then
    the K best groups): values [Bq, K], ids[col] [Bq, K]. Exact up to ties between equal
    values (which the certificate never trusts)."""
    Bq, n = d.shape
    if n < K * g or n % g:
        neg, sel = jax.lax.top_k(-d, K)
        return -neg, ids[sel]
    dg = d.reshape(Bq, n // g, g)
    _, gs = jax.lax.top_k(-jnp.min(dg, axis=2), K)  # [Bq, K] best groups
    cand = jnp.take_along_axis(dg, gs[:, :, None], axis=1).reshape(Bq, K * g)
    col = (gs[:, :, None] * g + jnp.arange(g)).reshape(Bq, K * g)
    neg, sel = jax.lax.top_k(-cand, K)
    return -neg, ids[jnp.take_along_axis(col, sel, axis=1)]


def _lower(eta, qq, bmin, bmax, baamax):
    """Least value brute force can give any structure of the blocks: [Bq, R] -> [Bq, n] (the LAESA
    bound less float32 rounding, squared less ``C_BF (|q|^2 + max |a|^2)``)."""
    e = eta[:, None, :]
    gap = jnp.maximum(jnp.maximum(bmin[None] - e, e - bmax[None]), 0.0) - 1e-5 * (e + bmax[None] + 1.0)
    lb = jnp.maximum(jnp.max(gap, axis=-1), 0.0)
    return lb * lb - C_BF * (qq[:, None] + baamax[None])


@cached_jit(static_argnames=("k", "K2", "T", "S", "CB", "H"))
def pruned_kernel(q, m, *, k: int, K2: int, T: int, S: int, CB: int, H: int):
    """Pruned top-K2 of a query chunk q [Bq, D] (m: a ``Matcher``): product-formula values
    [Bq, K2], database indices [Bq, K2], the final threshold [Bq] (every structure not scored
    has a brute-force value above it), the largest |a|^2 scored [] and the blocks scored []."""
    s, bl = m.slabs, m.blocks
    Bq = q.shape[0]
    R = m.rep_desc.shape[0]
    nb = bl.bmin.shape[0] - 1
    GB = bl.gbkmin.shape[1]
    qq = jnp.sum(q * q, axis=-1)
    eta = res_direct(q[:, None, :], m.rep_desc[None])  # [Bq, R]
    bd, bi = _seed(eta * eta, m.rep_idx, K2)  # the representatives are structures too
    slack = 2.0 * C_BF * (qq + bl.amax)
    desc_b = s.desc.reshape(nb + 1, T, -1)
    aa_b = s.aa.reshape(nb + 1, T)
    og_b = s.orig.reshape(nb + 1, T)

    def score(blk, a):
        """Merge the rows of blocks blk [S'] into the lists."""
        bd, bi, am = a
        am = jnp.maximum(am, jnp.max(jnp.where(blk < nb, bl.baamax[blk], 0.0)))
        rws = desc_b[blk].reshape(-1, desc_b.shape[-1])
        d = jnp.maximum(qq[:, None] + aa_b[blk].reshape(-1)[None] - 2.0 * (q @ rws.T), 0.0)  # [Bq, S' T]
        og = og_b[blk].reshape(-1)
        d = jnp.where(og[None] >= 0, d, jnp.inf)

        def upd(a):
            return merge(a[0], a[1], *_topk(d, og, K2), K2)

        # once the first blocks are in, most improve no list: skip their top-k
        bd, bi = jax.lax.cond(jnp.any(jnp.min(d, axis=1) < bd[:, K2 - 1]), upd, lambda a: a, (bd, bi))
        return bd, bi, am

    # home blocks: where each query's key falls in its nearest group; the chunk's distinct
    # ones (at most H: similar queries share them) are scored first, for every query
    g0 = jnp.argmin(eta, axis=1)
    e0 = eta[jnp.arange(Bq), g0]
    pos = jax.vmap(jnp.searchsorted)(bl.gbkmax[g0], e0)
    home = jnp.where(bl.gnb[g0] > 0, bl.gb0[g0] + jnp.clip(pos, 0, bl.gnb[g0] - 1), nb)  # [Bq]
    hs = jnp.unique(home, size=H, fill_value=nb).astype(jnp.int32)  # [H]
    bd, bi, am = score(hs, (bd, bi, jnp.float32(0.0)))
    thr = bd[:, k - 1] + slack  # [Bq]

    # candidate blocks: the own-pivot shell of radius rho in every group (a run of blocks)
    rho = jnp.sqrt(thr + C_BF * (qq + bl.amax))[:, None]  # [Bq, 1]
    rad = rho + 1e-5 * (2.0 * eta + rho + 1.0)  # [Bq, R]
    search = lambda side: jax.vmap(functools.partial(jnp.searchsorted, side=side), in_axes=(0, 1), out_axes=1)  # noqa: E731
    lo = search("left")(bl.gbkmax, eta - rad)
    hi = jnp.minimum(search("right")(bl.gbkmin, eta + rad), bl.gnb[None])
    ne = hi > lo
    ulo = jnp.min(jnp.where(ne, lo, GB), axis=0)  # [R] the chunk's union
    ncand = jnp.maximum(jnp.max(jnp.where(ne, hi, 0), axis=0) - ulo, 0)
    cum = jnp.cumsum(ncand)
    total = cum[-1]

    # loop 1: the full bound of the candidates, CB at a time -> the needed blocks
    def b1(c):
        it, ids, keyb, cnt = c
        j = it * CB + jnp.arange(CB)
        r = jnp.minimum(jnp.searchsorted(cum, j, side="right"), R - 1)
        blk = jnp.where(j < total, bl.gb0[r] + ulo[r] + (j - (cum[r] - ncand[r])), nb)
        low = _lower(eta, qq, bl.bmin[blk], bl.bmax[blk], bl.baamax[blk])  # [Bq, CB]
        home_blk = jnp.any(blk[:, None] == hs[None, :], axis=1)
        need = (low <= thr[:, None]) & ~home_blk[None] & (blk[None] < nb)
        anyn = jnp.any(need, axis=0)
        at = jnp.where(anyn, cnt + jnp.cumsum(anyn) - 1, nb)
        ids = ids.at[at].set(blk)
        keyb = keyb.at[at].set(jnp.min(jnp.where(need, low, jnp.inf), axis=0))
        return it + 1, ids, keyb, cnt + jnp.sum(anyn)

    init1 = (jnp.int32(0), jnp.full(nb + 1, nb, jnp.int32), jnp.full(nb + 1, jnp.inf), jnp.int32(0))
    _, ids, keyb, cnt = jax.lax.while_loop(lambda c: c[0] * CB < total, b1, init1)
    keyb = keyb.at[nb].set(jnp.inf)
    order = jnp.concatenate([ids[jnp.argsort(keyb)], jnp.full(S, nb, jnp.int32)])  # least bound first

    # loop 2: the needed blocks S at a time, re-tested against the thresholds so far
    def b2(c):
        it, bd, bi, am, thr, nsc = c
        blk = jax.lax.dynamic_slice_in_dim(order, it * S, S)  # [S]
        low = _lower(eta, qq, bl.bmin[blk], bl.bmax[blk], bl.baamax[blk])
        go = jnp.any((low <= thr[:, None]) & (blk[None] < nb))
        bd, bi, am = jax.lax.cond(go, lambda a: score(blk, a), lambda a: a, (bd, bi, am))
        thr = jnp.minimum(thr, bd[:, k - 1] + slack)
        return it + 1, bd, bi, am, thr, nsc + jnp.where(go, jnp.sum(blk < nb), 0)

    init2 = (jnp.int32(0), bd, bi, am, thr, jnp.int32(0))
    _, bd, bi, am, thr, nsc = jax.lax.while_loop(lambda c: c[0] * S < cnt, b2, init2)
    return bd, bi, thr, am, nsc + jnp.sum(hs < nb)


def certify(desc, rep_idx, q, bd, bi, thr, amax_scored, res, k: int, chunk: int = 2048) -> np.ndarray:
    """``certify_chunk`` over chunks of ``chunk`` queries (its float64 temporaries stay small
    enough to be reused from the heap rather than mapped afresh for every call)."""
    parts = [certify_chunk(desc, rep_idx, *(x[s : s + chunk] for x in (q, bd, bi, thr, amax_scored, res)), k)
             for s in range(0, len(q), chunk)]
    return np.concatenate(parts) if parts else np.zeros(0, bool)


def certify_chunk(desc, rep_idx, q, bd, bi, thr, amax_scored, res, k: int) -> np.ndarray:
    """[B] bool: brute force's k-set (and its order where equal re-scored values show it) is
    provably the found one, whatever its float32 rounding (host, float64).

    Args: desc [N, D], rep_idx [R]; bd, bi [B, K2] the kernel's lists; thr [B] its thresholds;
    amax_scored [B] the largest |a|^2 scored; res [B, k] the sorted re-scored top-k."""
    top = bi[:, :k]
    ok = np.all(top >= 0, axis=1) & np.all(np.isfinite(bd[:, :k]), axis=1)
    q64 = q.astype(np.float64)
    Q = (q64 * q64).sum(axis=1)[:, None]  # [B, 1]

    def bounds(j):  # float64 squared Res of the float32 descriptors +- brute force's error
        a = desc[np.maximum(j, 0)].astype(np.float64)
        diff = q64[:, None, :] - a
        D = (diff * diff).sum(axis=-1)
        eps = C_BF * (Q + (a * a).sum(axis=-1)) + 1e-9 * (1.0 + D)
        return D - eps, D + eps

    lo, up = bounds(bi)
    UT = up[:, :k].max(axis=1)
    rest = bi[:, k:] >= 0  # scored, listed, not in the top-k
    ok &= np.all(~rest | (lo[:, k:] > UT[:, None]), axis=1)
    # the representatives (scored by eta, not by the product): each checked
    # (by the float64 product formula, one matrix product: its own error is below
    # 1e-13 (|q|^2 + |a|^2) for D <= 40 terms, covered with slack by the 1e-12 term)
    r64 = desc[rep_idx].astype(np.float64)  # [R, D]
    RA = (r64 * r64).sum(axis=1)[None]  # [1, R]
    RD = Q + RA - 2.0 * (q64 @ r64.T)  # [B, R]
    rlo = RD - (C_BF + 1e-12) * (Q + RA) - 1e-9 * (1.0 + np.abs(RD))
    in_top = (rep_idx[None, :, None] == top[:, None, :]).any(axis=2)
    ok &= np.all(in_top | (rlo > UT[:, None]), axis=1)
    # scored members not listed: at least the last listed value (when the list is full)
    last = bd[:, -1].astype(np.float64)
    full = np.isfinite(last)
    last = np.where(full, last, 0.0)
    am = amax_scored.astype(np.float64) * (1 + 1e-6)
    ok &= ~full | (last - 2.0 * C_BF * (Q[:, 0] + am) - 1e-6 * (1.0 + np.abs(last)) > UT)
    # not scored: brute force's value is above the final threshold
    ok &= thr.astype(np.float64) * (1.0 - 1e-6) - 1e-6 > UT
    # the order handed to the re-scoring shows only where re-scored values tie: there it must
    # be brute force's (its own value, then index)
    tie = np.any(res[:, 1:] == res[:, :-1], axis=1)
    sure = np.ones(len(q), bool)
    for i in range(k - 1):
        a, b = top[:, i], top[:, i + 1]
        same = np.all(desc[np.maximum(a, 0)] == desc[np.maximum(b, 0)], axis=1) & (a < b)
        sure &= (lo[:, i + 1] > up[:, i]) | same
    return ok & (sure | ~tie)
