"""The loop version of ``pfmap_jax.data.windows.windows_from_frame`` (before it was
vectorised), kept as the independent reference the vectorised engine is tested against.
Slow on purpose: Python loops over frames and samples, dense frames x agents arrays."""
from __future__ import annotations

import numpy as np
import pandas as pd

from pfmap_jax.data.windows import WindowConfig
from pfmap_jax.types import Batch

# the fewest agents fully present in a window for it to be scored (docs/method.md: Social GAN's
# windows need a second agent; "single" scores lone agents too)
PROTOCOLS = {"sgan": 2, "single": 1}


def empty_batch(cfg: WindowConfig) -> Batch:
    """No samples, every field shaped as ``cfg`` fixes (obstacle slots: ``max_segments``,
    ``max_circles``)."""
    f, p, K, L = cfg.obs_len, cfg.pred_len, cfg.max_neighbours, cfg.history_len
    S, C = cfg.max_segments, cfg.max_circles
    z = np.zeros
    return Batch(
        obs=z((0, f, 2)), fut=z((0, p, 2)), fut_known=z(0, bool), nbr=z((0, K, f, 2)), nbr_mask=z((0, K, f), bool),
        hist=z((0, L, 2)), hist_mask=z((0, L), bool), hist_nn=z((0, L)), seg=z((0, S, 4)), seg_mask=z((0, S), bool),
        circ=z((0, C, 3)), circ_mask=z((0, C), bool), origin=z((0, 2)), rotation=z((0, 2, 2)),
        scene=z(0, object), start_frame=z(0, np.int64), agent_id=z(0), obs_steps=z(0, np.int64),
        nbr_fut=z((0, K, p, 2)), nbr_fut_mask=z((0, K, p), bool),
    )


def _dense(df: pd.DataFrame):
    """Frames x agents dense arrays: frames [F], agents [A], pos [F, A, 2], present [F, A]."""
    frames, fi = np.unique(df["frame"].to_numpy(), return_inverse=True)
    agents, ai = np.unique(df["agent_id"].to_numpy(), return_inverse=True)
    pos = np.zeros((len(frames), len(agents), 2))
    present = np.zeros((len(frames), len(agents)), dtype=bool)
    pos[fi, ai] = df[["x", "y"]].to_numpy()
    present[fi, ai] = True
    return frames, agents, pos, present


def _nearest_other(pos, present):
    """Distance from each agent to its nearest other present agent, per frame: [F, A] (inf alone)."""
    out = np.full(present.shape, np.inf)
    for t in range(pos.shape[0]):
        idx = np.flatnonzero(present[t])
        if len(idx) < 2:
            continue
        p = pos[t, idx]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        out[t, idx] = d.min(axis=1)
    return out


def _frames_and_heading(obs, hist, hist_mask, min_move):
    """Agent frame per sample: origin [B, 2], rotation [B, 2, 2] (columns = local x, y axes)."""
    origin = obs[:, -1]
    head = obs[:, -1] - obs[:, 0]
    norm = np.linalg.norm(head, axis=-1)
    still = norm < min_move
    if still.any():
        # heading of the last real displacement in the longer history, else the world x axis
        d = np.diff(hist, axis=1)  # [B, L-1, 2]
        ok = hist_mask[:, 1:] & hist_mask[:, :-1] & (np.linalg.norm(d, axis=-1) >= min_move)
        for b in np.flatnonzero(still):
            nz = np.flatnonzero(ok[b])
            head[b] = d[b, nz[-1]] if len(nz) else (1.0, 0.0)
        norm = np.linalg.norm(head, axis=-1)
    ex = head / norm[:, None]
    ey = np.stack([-ex[:, 1], ex[:, 0]], axis=-1)
    return origin, np.stack([ex, ey], axis=-1)


def _local(world, origin, rot):
    """World -> agent frame for arrays [B, ..., 2]."""
    shape = world.shape
    w = world.reshape(shape[0], -1, 2) - origin[:, None]
    return np.einsum("bji,btj->bti", rot, w).reshape(shape)


def windows_from_frame(
    df: pd.DataFrame, cfg: WindowConfig, *, name: str = "", obstacles=None, future: bool = True
) -> Batch:
    """All samples of one trajectory table under ``cfg.protocol``. Host-side.

    ``obstacles`` is ``(segments [S, 4], circles [C, 3])`` in world coordinates, or None.

    ``future=False`` is the prediction mode of ``pfmap predict``: windows span only the
    ``f`` observed frames, every agent fully present in one is a sample (a lone agent
    too), ``fut`` is zeros and ``fut_known`` False. An agent seen in fewer than ``f``
    consecutive frames is never dropped: it gets one sample ending at its last frame,
    its track front-padded with its first position (so an agent seen once is predicted
    to stand still); ``Batch.obs_steps`` counts its real observed steps.
    """
    f = cfg.obs_len
    p = f + cfg.pred_len if future else f
    frames, agents, pos, present = _dense(df)
    F, A = present.shape
    if future and F < p:
        return empty_batch(cfg)
    csum = np.concatenate([np.zeros((1, A), int), np.cumsum(present, axis=0)])
    full = (csum[p:] - csum[:-p]) == p  # [F - p + 1, A] fully present in window starting at w
    counts = full.sum(axis=1)
    wins = np.flatnonzero(counts >= (PROTOCOLS[cfg.protocol] if future else 1))
    w_idx, a_idx = np.nonzero(full[wins])
    w_idx = wins[w_idx]
    last_idx = w_idx + f - 1  # frame index of the last observed step
    steps = w_idx[:, None] + np.arange(p)  # [B, f+p]
    track = pos[steps, a_idx[:, None]]  # [B, f+p, 2]
    obs_w = track[:, :f]
    fut_w = track[:, f:] if future else np.zeros((len(w_idx), cfg.pred_len, 2))
    obs_steps = np.full(len(w_idx), f)
    if not future:
        short = np.flatnonzero(~full.any(axis=0)) if full.size else np.arange(A)
        extra_obs, extra_last, extra_n = [], [], []
        for a in short:
            rows = np.flatnonzero(present[:, a])[-f:]
            tr = pos[rows, a]
            extra_obs.append(np.concatenate([np.repeat(tr[:1], f - len(rows), axis=0), tr]))
            extra_last.append(rows[-1])
            extra_n.append(len(rows))
        if short.size:
            a_idx = np.concatenate([a_idx, short])
            last_idx = np.concatenate([last_idx, extra_last])
            w_idx = np.concatenate([w_idx, np.array(extra_last) - np.array(extra_n) + 1])
            obs_w = np.concatenate([obs_w, np.stack(extra_obs)])
            fut_w = np.zeros((len(a_idx), cfg.pred_len, 2))
            obs_steps = np.concatenate([obs_steps, extra_n])
    B = len(a_idx)
    if B == 0:
        return empty_batch(cfg)
    nn = _nearest_other(pos, present)

    # long-term history: the agent's positions at frames <= last observed frame
    L = cfg.history_len
    hist_w = np.zeros((B, L, 2))
    hist_mask = np.zeros((B, L), dtype=bool)
    hist_nn = np.full((B, L), np.inf)
    for b in range(B):
        rows = np.flatnonzero(present[: last_idx[b] + 1, a_idx[b]])[-L:]
        n = len(rows)
        hist_w[b, L - n :] = pos[rows, a_idx[b]]
        hist_mask[b, L - n :] = True
        hist_nn[b, L - n :] = nn[rows, a_idx[b]]

    # neighbours: other agents seen in the observed frames, K nearest at the last step
    K = cfg.max_neighbours
    P = cfg.pred_len
    nbr_w = np.zeros((B, K, f, 2))
    nbr_mask = np.zeros((B, K, f), dtype=bool)
    nfut_w = np.zeros((B, K, P, 2))  # the chosen neighbours at the future frames (scoring only)
    nfut_mask = np.zeros((B, K, P), dtype=bool)
    for b in range(B):
        raw_rows = np.arange(last_idx[b] - f + 1, last_idx[b] + 1)  # short tracks may start < 0
        obs_rows = raw_rows.clip(0)
        seen = present[obs_rows].copy()  # [f, A]
        seen[raw_rows < 0] = False
        seen[:, a_idx[b]] = False
        cand = np.flatnonzero(seen.any(axis=0))
        if len(cand) == 0:
            continue
        # distance at each neighbour's latest observed step
        last_t = f - 1 - np.argmax(seen[::-1, cand], axis=0)
        dist = np.linalg.norm(pos[obs_rows[last_t], cand] - obs_w[b, last_t], axis=-1)
        keep = cand[np.argsort(dist, kind="stable")[:K]]
        nbr_w[b, : len(keep)] = np.transpose(pos[obs_rows][:, keep], (1, 0, 2))
        nbr_mask[b, : len(keep)] = seen[:, keep].T
        if future:
            for n, a in enumerate(keep):
                for s in range(P):
                    fr = last_idx[b] + 1 + s
                    if fr < F and present[fr, a]:
                        nfut_w[b, n, s] = pos[fr, a]
                        nfut_mask[b, n, s] = True

    # transform to agent frames
    origin, rot = _frames_and_heading(obs_w, hist_w, hist_mask, cfg.min_move)
    segs, circs = obstacles if obstacles is not None else (np.zeros((0, 4)), np.zeros((0, 3)))
    S = max(cfg.max_segments, len(segs))
    C = max(cfg.max_circles, len(circs))
    seg = np.zeros((B, S, 4))
    seg_mask = np.zeros((B, S), dtype=bool)
    circ = np.zeros((B, C, 3))
    circ_mask = np.zeros((B, C), dtype=bool)
    if len(segs):
        ends = np.broadcast_to(segs.reshape(1, -1, 2, 2), (B, len(segs), 2, 2))
        seg[:, : len(segs)] = _local(ends, origin, rot).reshape(B, -1, 4)
        seg_mask[:, : len(segs)] = True
    if len(circs):
        cen = np.broadcast_to(circs[None, :, :2], (B, len(circs), 2))
        circ[:, : len(circs), :2] = _local(cen, origin, rot)
        circ[:, : len(circs), 2] = circs[:, 2]
        circ_mask[:, : len(circs)] = True
    nbr_local = np.where(nbr_mask[..., None], _local(nbr_w, origin, rot), 0.0)
    hist_local = np.where(hist_mask[..., None], _local(hist_w, origin, rot), 0.0)
    nfut_local = np.where(nfut_mask[..., None], _local(nfut_w, origin, rot), 0.0)
    return Batch(
        obs=_local(obs_w, origin, rot),
        fut=_local(fut_w, origin, rot),
        fut_known=np.full(B, future),
        nbr=nbr_local,
        nbr_mask=nbr_mask,
        hist=hist_local,
        hist_mask=hist_mask,
        hist_nn=hist_nn,
        seg=seg,
        seg_mask=seg_mask,
        circ=circ,
        circ_mask=circ_mask,
        origin=origin,
        rotation=rot,
        scene=np.full(B, name, dtype=object),
        start_frame=frames[w_idx].astype(np.int64),
        agent_id=agents[a_idx],
        obs_steps=obs_steps.astype(np.int64),
        nbr_fut=nfut_local,
        nbr_fut_mask=nfut_mask,
    )
