"""Host-side windowing: trajectory files -> padded ``Batch`` of query structures.

Protocols (named, printed and recorded with every evaluation):

``sgan``   (default) the Social-GAN loader: slide a window of ``f + p`` consecutive frame
           numbers (those present in the file), stride 1; an agent present in all of
           them is fully present; the window counts when at least two agents are fully
           present, and each of them is a sample.
``single`` the same, but a window with a single fully present agent counts too.

Neighbours are the other agents seen in the window's observed frames (the K nearest at
the last observed step, each with a per-step mask). The long-term history of a sample
is every position of its agent in the file up to its last observed frame (the most
recent ``history_len``), with the distance to its nearest other agent at each of them.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib

import numpy as np
import pandas as pd

from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.types import Batch

PROTOCOLS = {"sgan": 2, "single": 1}  # name -> fewest fully present agents a window needs


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """Static windowing configuration (fixes the Batch's shapes)."""

    obs_len: int = 8  # f
    pred_len: int = 12  # p
    protocol: str = "sgan"
    max_neighbours: int = 12  # K
    history_len: int = 64  # L
    max_segments: int = 16  # S (grown to fit a scene with more)
    max_circles: int = 8  # C
    min_move: float = 1e-6  # metres: below this an agent "has not moved" for its heading

    def __post_init__(self):
        check_choice("protocol", self.protocol, tuple(PROTOCOLS))
        if self.obs_len < 2:
            raise DataError("obs_len must be at least 2")
        if self.pred_len < 1:
            raise DataError("pred_len must be at least 1")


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
    nbr_w = np.zeros((B, K, f, 2))
    nbr_mask = np.zeros((B, K, f), dtype=bool)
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
    )


def empty_batch(cfg: WindowConfig) -> Batch:
    """A batch with no samples and the shapes ``cfg`` fixes."""
    f, p, K, L = cfg.obs_len, cfg.pred_len, cfg.max_neighbours, cfg.history_len
    z = np.zeros
    return Batch(
        z((0, f, 2)), z((0, p, 2)), z(0, bool), z((0, K, f, 2)), z((0, K, f), bool),
        z((0, L, 2)), z((0, L), bool), z((0, L)), z((0, cfg.max_segments, 4)),
        z((0, cfg.max_segments), bool), z((0, cfg.max_circles, 3)), z((0, cfg.max_circles), bool),
        z((0, 2)), z((0, 2, 2)), np.zeros(0, dtype=object), z(0, np.int64), z(0), z(0, np.int64),
    )


def concat(batches: list[Batch]) -> Batch:
    """Concatenate batches along B, padding S and C to the largest."""
    batches = [b for b in batches if b.size] or batches[:1]
    S = max(b.seg.shape[1] for b in batches)
    C = max(b.circ.shape[1] for b in batches)

    def pad(a, n, axis=1):
        w = [(0, 0)] * a.ndim
        w[axis] = (0, n - a.shape[axis])
        return np.pad(a, w)

    fixed = [
        b._replace(seg=pad(b.seg, S), seg_mask=pad(b.seg_mask, S), circ=pad(b.circ, C), circ_mask=pad(b.circ_mask, C))
        for b in batches
    ]
    return Batch(*(np.concatenate(parts, axis=0) for parts in zip(*fixed)))


def load_file(path, cfg: WindowConfig, *, obstacles=None) -> Batch:
    """Windows of one file. Bundled sequences get their bundled obstacles automatically."""
    stem = file_stem(path)
    if obstacles is None:
        obstacles = bundled_obstacles(stem)
    return windows_from_frame(read_trajectories(path), cfg, name=stem, obstacles=obstacles)


@functools.lru_cache(maxsize=32)
def scene_batch(scene: str, part: str, window: WindowConfig) -> Batch:
    """All samples of one scene's split (``test``, ``train`` or ``val``), concatenated (cached)."""
    return concat([load_file(p, window) for p in split_files(scene, part)])


def fingerprint(batch: Batch, cfg: WindowConfig) -> str:
    """Short hash of the protocol and the (scene, first frame, agent) of every sample."""
    h = hashlib.sha1(f"{cfg.protocol}|{cfg.obs_len}|{cfg.pred_len}|".encode())
    for s, fr, a in zip(batch.scene, batch.start_frame, batch.agent_id):
        h.update(f"{s}:{int(fr)}:{float(a):g};".encode())
    return h.hexdigest()[:12]
