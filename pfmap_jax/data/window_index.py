"""The vectorised windowing engine behind ``windows.windows_from_frame`` and ``iter_windows``.

Host-side NumPy with no Python loop over samples or frames; the same samples, order and values,
bit for bit, as the loop reference ``tests/data/windows_ref.py``. Layout (no dense frames x
agents array):

* the rows sorted by (agent, frame index), CSR over agents (``astart``) and over frames
  (``fptr``); a window of ``n`` frames from row ``j`` is fully present when
  ``T[j + n - 1] - T[j] == n - 1`` within one agent;
* nearest-other distances per frame, frames of similar crowd size in padded [G, n, n] blocks;
* neighbour candidates by last observed frame ``e`` (one CSR of (agent, last row)); the K
  nearest by ``np.partition``, ties by agent index (``argsort(kind="stable")[:K]``)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd

from pfmap_jax.types import Batch

_PAIR_BUDGET = 1 << 21  # elements per nearest-other block [G, n, n]
_NBR_BUDGET = 1 << 18  # elements per neighbour block [Bc, M]


class WindowIndex(NamedTuple):
    """Per-file index (rows in agent-major order) and the sample table."""

    frames: np.ndarray  # [F] unique frame numbers
    agents: np.ndarray  # [A] unique agent ids (dtype of the input column)
    T: np.ndarray  # [R] frame index of each row (agent-major order)
    key: np.ndarray  # [R] agent index * F + frame index of each row (ascending: the row order)
    Ag: np.ndarray  # [R] agent index of each row
    X: np.ndarray  # [R + 1] float64 positions (row R = -1: 0, the "absent" sentinel)
    Y: np.ndarray  # [R + 1]
    nn: np.ndarray  # [R + 1] distance to the nearest other agent in the row's frame (inf alone; sentinel inf)
    astart: np.ndarray  # [A] first row of each agent
    cptr: np.ndarray  # [F + 1] CSR over the last observed frame e of neighbour candidates
    c_agent: np.ndarray  # [P] candidate agent (ascending within e)
    c_row: np.ndarray  # [P] its last row in frames e - f + 1 .. e
    c_step: np.ndarray  # [P + 1] the observed step of that row (0 .. f-1; sentinel 0)
    c_x: np.ndarray  # [P + 1] its position (sentinel: inf, never chosen)
    c_y: np.ndarray  # [P + 1]
    pair_rows: np.ndarray  # [P + 1, f] its rows at each observed step of the window, -1 absent
    self_pair: np.ndarray  # [R] the candidate pair of a row in the window ending at its frame
    s_agent: np.ndarray  # [B] sample agent index
    s_last: np.ndarray  # [B] row of the sample's last observed step
    s_n: np.ndarray  # [B] real observed steps (f, or fewer for front-padded short tracks)
    s_start: np.ndarray  # [B] frame index of the first observed step


def _nearest_other(T_f, XY_f, fptr):
    """Nearest-other distance of every row in frame-major order: [R] (inf when alone)."""
    R = len(T_f)
    out = np.full(R, np.inf)
    n = np.diff(fptr)
    fr = np.flatnonzero(n >= 2)
    fr = fr[np.argsort(n[fr], kind="stable")]
    i = 0
    while i < len(fr):
        nmax = int(n[fr[i]])
        # grow the group while the padded block fits the budget
        G = max(1, _PAIR_BUDGET // (nmax * nmax))
        grp = fr[i : i + G]
        nmax = int(n[grp[-1]])
        G = max(1, _PAIR_BUDGET // (nmax * nmax))
        grp = fr[i : i + G]
        nmax = int(n[grp[-1]])
        i += len(grp)
        ar = np.arange(nmax)
        valid = ar[None, :] < n[grp][:, None]  # [G, n]
        idx = np.where(valid, fptr[grp][:, None] + ar[None, :], 0)
        x, y = XY_f[idx, 0], XY_f[idx, 1]
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        d2 = dx * dx
        d2 += dy * dy
        d2[:, ar, ar] = np.inf
        d2[~np.broadcast_to(valid[:, None, :], d2.shape)] = np.inf
        m = d2.min(axis=2)
        out[idx[valid]] = np.sqrt(m[valid])
    return out


def _samples(T, Ag, astart, cnt, fo, F, f, p, thr, future):
    """(agent, last row, real steps, first frame index) [B] each of the samples, or None: the
    fully present windows of ``p`` frames by (start, agent) in frames with ``thr`` of them, and
    without a future one front-padded sample per agent that has no full window."""
    R = len(T)
    full = np.zeros(R, bool)
    if R >= p:
        j = np.arange(R - p + 1)
        full[: R - p + 1] = (Ag[j + p - 1] == Ag[j]) & (T[j + p - 1] - T[j] == p - 1)
    counts = np.bincount(T[full], minlength=F)
    ok = full & (counts[T] >= thr)
    js = fo[ok[fo]]
    s_agent, s_last, s_n, s_start = Ag[js], js + f - 1, np.full(len(js), f, np.int64), T[js]
    if not future:
        has = np.zeros(len(astart), bool)
        has[Ag[full]] = True
        short = np.flatnonzero(~has)
        if short.size:
            last = astart[short] + cnt[short] - 1
            n = np.minimum(cnt[short], f)
            s_agent = np.concatenate([s_agent, short])
            s_last = np.concatenate([s_last, last])
            s_n = np.concatenate([s_n, n])
            s_start = np.concatenate([s_start, T[last] - n + 1])
    if len(s_agent) == 0:
        return None
    return tuple(a.astype(np.int64) for a in (s_agent, s_last, s_n, s_start))


def _candidates(T, Ag, XY, astart, F, A, f):
    """The neighbour candidates by last observed frame e (``WindowIndex``'s c_* fields): row j
    is the last presence of its agent in frames e - f + 1 .. e for e in [T[j], min(T[j] + f - 1,
    next T - 1, F - 1)]."""
    R = len(T)
    nxt = np.full(R, np.iinfo(np.int64).max // 4)
    same = Ag[1:] == Ag[:-1]
    nxt[:-1][same] = T[1:][same]
    ln = np.minimum(np.minimum(f, nxt - T), F - T)  # >= 1
    rows = np.repeat(np.arange(R), ln)
    off = np.arange(len(rows)) - np.repeat(np.cumsum(ln) - ln, ln)
    e = T[rows] + off
    key = e * A + Ag[rows]
    ko = np.argsort(key, kind="stable")
    rows, e, off = rows[ko], e[ko], off[ko]
    cptr = np.concatenate([[0], np.cumsum(np.bincount(e, minlength=F))]).astype(np.int64)
    Pn = len(rows)
    c_agent = Ag[rows]
    c_step = np.append(f - 1 - off, 0).astype(np.int64)
    self_pair = np.empty(R, np.int64)
    z = np.flatnonzero(off == 0)
    self_pair[rows[z]] = z
    c_x = np.append(XY[rows, 0], np.inf)
    c_y = np.append(XY[rows, 1], np.inf)
    # each pair's rows at the window's observed steps: back from its last row
    ridx = np.int32 if R < 2**31 - 1 else np.int64
    pair_rows = np.full((Pn + 1, f), -1, ridx)
    for o in range(f):
        jj = rows - o
        stp = c_step[:Pn] - (T[rows] - T[np.maximum(jj, 0)])
        good = (jj >= astart[c_agent]) & (stp >= 0)
        pair_rows[np.flatnonzero(good), stp[good]] = jj[good]

    return cptr, c_agent, rows.astype(np.int64), c_step, c_x, c_y, pair_rows, self_pair


def build_index(df: pd.DataFrame, cfg, *, future: bool = True, min_agents: int = 2,
                context: bool = True) -> WindowIndex | None:
    """Sort once, find the samples, precompute the per-frame index (None when there are no samples).

    ``min_agents``: the fewest fully present agents a window needs (1 when ``future`` is False);
    ``context=False`` skips the neighbour candidates and nearest-other distances."""
    f = cfg.obs_len
    p = f + cfg.pred_len if future else f
    fr_all = df["frame"].to_numpy()
    ag_all = df["agent_id"].to_numpy()
    xy_all = np.asarray(df[["x", "y"]].to_numpy(), dtype=np.float64)
    frames, ti = np.unique(fr_all, return_inverse=True)
    agents, ai = np.unique(ag_all, return_inverse=True)
    F, A, R = len(frames), len(agents), len(fr_all)
    if R == 0 or (future and F < p):
        return None
    ti = ti.reshape(-1).astype(np.int64)
    ai = ai.reshape(-1).astype(np.int64)
    o = np.argsort(ai * F + ti, kind="stable")  # agent-major
    T, Ag, XY = ti[o], ai[o], xy_all[o]
    cnt = np.bincount(Ag, minlength=A)
    astart = np.concatenate([[0], np.cumsum(cnt)[:-1]]).astype(np.int64)
    fo = np.argsort(T, kind="stable")  # frame-major order of the agent-major rows
    fptr = np.concatenate([[0], np.cumsum(np.bincount(T, minlength=F))]).astype(np.int64)

    samples = _samples(T, Ag, astart, cnt, fo, F, f, p, min_agents if future else 1, future)
    if samples is None:
        return None
    X = np.append(XY[:, 0], 0.0)
    Y = np.append(XY[:, 1], 0.0)
    if not context:
        z, zf = np.zeros(1, np.int64), np.zeros(1)
        return WindowIndex(frames, agents, T, Ag * F + T, Ag, X, Y, np.full(R + 1, np.inf), astart,
                           np.zeros(F + 1, np.int64),
                           z[:0], z[:0], z, zf, zf, np.full((1, f), -1, np.int32), np.zeros(R, np.int64), *samples)

    cptr, c_agent, rows, c_step, c_x, c_y, pair_rows, self_pair = _candidates(T, Ag, XY, astart, F, A, f)
    nn_f = _nearest_other(T[fo], XY[fo], fptr)
    nn = np.full(R + 1, np.inf)
    nn[fo] = nn_f
    return WindowIndex(frames, agents, T, Ag * F + T, Ag, X, Y, nn, astart, cptr, c_agent, rows, c_step, c_x, c_y,
                       pair_rows, self_pair, *samples)


def _neighbours(ix: WindowIndex, ox, oy, sa, sl, K: int, f: int):
    """The K nearest candidates of each sample as candidate pairs [B, K] (``len(ix.c_row)``: none).

    ox, oy [B, f]: the observed tracks (world); candidates are the others seen in the observed
    frames, by distance at their latest observed step; ties by agent index."""
    B = len(sa)
    P = len(ix.c_row)
    e = ix.T[sl]
    c0 = ix.cptr[e]
    m = ix.cptr[e + 1] - c0
    self_col = ix.self_pair[sl] - c0  # the sample's own agent among its candidates
    oxf, oyf = ox.reshape(-1), oy.reshape(-1)
    pidx = np.full((B, K), P, np.int64)  # chosen candidate pairs, P = none
    order = np.argsort(e, kind="stable")  # similar candidate counts side by side
    s = 0
    while s < B:
        Mx = int(m[order[s]])
        step = max(1, _NBR_BUDGET // max(Mx, 1))
        blk = order[s : s + step]
        Mx = int(m[blk].max())
        step = max(1, _NBR_BUDGET // max(Mx, 1))
        blk = order[s : s + step]
        Mx = int(m[blk].max())
        s += len(blk)
        Bc = len(blk)
        ar = np.arange(Mx)
        col = c0[blk][:, None] + ar[None, :]
        col = np.where(ar[None, :] < m[blk][:, None], col, P)  # sentinel: position inf
        qi = (blk * f)[:, None] + np.take(ix.c_step, col)
        dx = np.take(ix.c_x, col) - np.take(oxf, qi)
        dy = np.take(ix.c_y, col) - np.take(oyf, qi)
        d = dx * dx
        d += dy * dy
        np.sqrt(d, out=d)
        d[np.arange(Bc), self_col[blk]] = np.inf
        if Mx > K:
            v = np.partition(d, K - 1, axis=1)[:, K - 1 : K]
            less = d < v
            eq = d == v
            need = K - less.sum(axis=1, keepdims=True)
            take = less | (eq & (np.cumsum(eq, axis=1) <= need))
            cols = np.nonzero(take)[1].reshape(Bc, K)
        else:
            cols = np.broadcast_to(ar, (Bc, Mx))
        dk = np.take_along_axis(d, cols, axis=1)
        so = np.argsort(dk, axis=1, kind="stable")
        cols = np.take_along_axis(cols, so, axis=1)
        kv = np.isfinite(np.take_along_axis(dk, so, axis=1))  # [Bc, k']
        pc = np.take_along_axis(col, cols, axis=1)
        pidx[blk, : cols.shape[1]] = np.where(kv, pc, P)
    return pidx


def _future_rows(ix: WindowIndex, pidx, e, P: int):
    """Rows of the chosen neighbours at the frames e + 1 .. e + P after the last observed
    frame e: pidx [B, K] candidate pairs (``len(ix.c_row)``: none), e [B] -> [B, K, P]
    (-1 where the neighbour is absent from that frame or the frame is past the file's end).
    One binary search of (agent, frame) in the row keys."""
    agent = np.append(ix.c_agent, -1)[pidx]  # [B, K]
    F = len(ix.frames)
    fi = e[:, None, None] + 1 + np.arange(P)[None, None, :]  # [B, 1, P]
    want = agent[:, :, None] * F + fi  # [B, K, P]
    r = np.searchsorted(ix.key, want)
    rc = np.minimum(r, len(ix.key) - 1)
    ok = (agent[:, :, None] >= 0) & (fi < F) & (r < len(ix.key)) & (ix.key[rc] == want)
    return np.where(ok, rc, -1)


def _to_local(px, py, ox0, oy0, rot, out, mask=None):
    """World planes px, py [b, n] -> agent frame in out [b, n, 2] (0 where ~mask), the einsum
    ``bji,btj->bti``'s numbers; ``+ 0.0`` turns the -0 of a masked negative value into +0."""
    wx = np.subtract(px, ox0[:, None])
    wy = np.subtract(py, oy0[:, None])
    t = np.empty_like(wx)
    u = np.empty_like(wx)
    for i in (0, 1):
        np.multiply(rot[:, 0, i][:, None], wx, out=t)
        np.multiply(rot[:, 1, i][:, None], wy, out=u)
        t += u
        if mask is not None:
            t *= mask
        t += 0.0
        out[..., i] = t


def _heading(ox, oy, hx, hy, hist_mask, min_move):
    """the per-sample heading rule of ``windows`` without its loop (same numbers): rot [b, 2, 2]."""
    h0 = ox[:, -1] - ox[:, 0]
    h1 = oy[:, -1] - oy[:, 0]
    norm = np.sqrt(h0 * h0 + h1 * h1)
    still = np.flatnonzero(norm < min_move)
    if still.size:
        dx = hx[still, 1:] - hx[still, :-1]
        dy = hy[still, 1:] - hy[still, :-1]
        hm = hist_mask[still]
        ok = hm[:, 1:] & hm[:, :-1] & (np.sqrt(dx * dx + dy * dy) >= min_move)
        last = ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=1)
        anyok = ok.any(axis=1)
        r = np.arange(len(still))
        h0[still] = np.where(anyok, dx[r, last], 1.0)
        h1[still] = np.where(anyok, dy[r, last], 0.0)
        norm = np.sqrt(h0 * h0 + h1 * h1)
    ex0, ex1 = h0 / norm, h1 / norm
    rot = np.empty((len(h0), 2, 2))
    rot[:, 0, 0], rot[:, 1, 0] = ex0, ex1
    rot[:, 0, 1], rot[:, 1, 1] = -ex1, ex0
    return rot


def _fill(ix: WindowIndex, lo: int, hi: int, cfg, obstacles, future: bool, out: dict, o: int,
          context: bool = True):
    """Samples lo..hi of the index into rows o.. of the output arrays (``window_batch``)."""
    f, P, L, K = cfg.obs_len, cfg.pred_len, cfg.history_len, cfg.max_neighbours
    sa, sl, sn = ix.s_agent[lo:hi], ix.s_last[lo:hi], ix.s_n[lo:hi]
    b = slice(o, o + hi - lo)
    oi = np.maximum(sl[:, None] - (f - 1) + np.arange(f), (sl - sn + 1)[:, None])  # front padding
    ox, oy = np.take(ix.X, oi), np.take(ix.Y, oi)
    hj = sl[:, None] - (L - 1) + np.arange(L)
    hmask = hj >= ix.astart[sa][:, None]
    hj = np.where(hmask, hj, -1)  # sentinel: position 0, nn inf
    hx, hy = np.take(ix.X, hj), np.take(ix.Y, hj)
    rot = _heading(ox, oy, hx, hy, hmask, cfg.min_move)
    ox0, oy0 = ox[:, -1].copy(), oy[:, -1].copy()
    out["origin"][b, 0], out["origin"][b, 1] = ox0, oy0
    out["rotation"][b] = rot
    _to_local(ox, oy, ox0, oy0, rot, out["obs"][b])
    if future:
        fj = sl[:, None] + 1 + np.arange(P)
        _to_local(np.take(ix.X, fj), np.take(ix.Y, fj), ox0, oy0, rot, out["fut"][b])
    else:
        z = np.zeros((hi - lo, P))
        _to_local(z, z, ox0, oy0, rot, out["fut"][b])
    if not context:  # the arrays stay as allocated: zeros, masks False, nn inf
        return
    out["hist_mask"][b] = hmask
    out["hist_nn"][b] = np.take(ix.nn, hj)
    _to_local(hx, hy, ox0, oy0, rot, out["hist"][b], hmask)
    pidx = _neighbours(ix, ox, oy, sa, sl, K, f)
    rows = np.take(ix.pair_rows, pidx, axis=0).reshape(hi - lo, K * f)
    nmask = rows >= 0
    out["nbr_mask"][b] = nmask.reshape(-1, K, f)
    _to_local(np.take(ix.X, rows), np.take(ix.Y, rows), ox0, oy0, rot, out["nbr"][b].reshape(-1, K * f, 2), nmask)
    if future:  # the same neighbours' true futures, for scoring only (never in a Query)
        frows = _future_rows(ix, pidx, ix.T[sl], P).reshape(hi - lo, K * P)
        fmask = frows >= 0
        out["nbr_fut_mask"][b] = fmask.reshape(-1, K, P)
        _to_local(np.take(ix.X, frows), np.take(ix.Y, frows), ox0, oy0, rot,
                  out["nbr_fut"][b].reshape(-1, K * P, 2), fmask)
    segs, circs = obstacles
    if len(segs):
        ends = segs.reshape(-1, 2, 2)
        n = len(segs)
        tmp = np.empty((hi - lo, 2 * n, 2))
        px = np.broadcast_to(ends[:, :, 0].reshape(1, -1), (hi - lo, 2 * n))
        py = np.broadcast_to(ends[:, :, 1].reshape(1, -1), (hi - lo, 2 * n))
        _to_local(px, py, ox0, oy0, rot, tmp)
        out["seg"][b, :n] = tmp.reshape(-1, n, 4)
        out["seg_mask"][b, :n] = True
    if len(circs):
        n = len(circs)
        tmp = np.empty((hi - lo, n, 2))
        px = np.broadcast_to(circs[None, :, 0], (hi - lo, n))
        py = np.broadcast_to(circs[None, :, 1], (hi - lo, n))
        _to_local(px, py, ox0, oy0, rot, tmp)
        out["circ"][b, :n, :2] = tmp
        out["circ"][b, :n, 2] = circs[:, 2]
        out["circ_mask"][b, :n] = True


def window_batch(ix: WindowIndex, lo: int, hi: int, cfg, name, obstacles, future: bool, sub: int = 2048,
                 context: bool = True) -> Batch:
    """Samples lo..hi as one Batch, built in sub-blocks of ``sub`` samples. ``context=False``: own
    tracks only; neighbours, history and obstacles empty (masks False, ``hist_nn`` inf)."""
    f, P, L, K = cfg.obs_len, cfg.pred_len, cfg.history_len, cfg.max_neighbours
    B = hi - lo
    segs, circs = obstacles if obstacles is not None else (np.zeros((0, 4)), np.zeros((0, 3)))
    S = max(cfg.max_segments, len(segs))
    C = max(cfg.max_circles, len(circs))
    new = np.empty if context else np.zeros  # without context these stay empty
    out = dict(
        obs=np.empty((B, f, 2)), fut=np.empty((B, P, 2)), nbr=new((B, K, f, 2)),
        nbr_mask=new((B, K, f), bool), hist=new((B, L, 2)), hist_mask=new((B, L), bool),
        hist_nn=np.empty((B, L)) if context else np.full((B, L), np.inf), seg=np.zeros((B, S, 4)),
        seg_mask=np.zeros((B, S), bool),
        circ=np.zeros((B, C, 3)), circ_mask=np.zeros((B, C), bool), origin=np.empty((B, 2)),
        rotation=np.empty((B, 2, 2)), nbr_fut=np.zeros((B, K, P, 2)), nbr_fut_mask=np.zeros((B, K, P), bool),
    )
    for s in range(lo, hi, sub):
        _fill(ix, s, min(hi, s + sub), cfg, (segs, circs), future, out, s - lo, context)
    return Batch(
        fut_known=np.full(B, future),
        scene=np.full(B, name, dtype=object),
        start_frame=ix.frames[ix.s_start[lo:hi]].astype(np.int64),
        agent_id=ix.agents[ix.s_agent[lo:hi]],
        obs_steps=ix.s_n[lo:hi].astype(np.int64),
        **out,
    )
