"""The others of a window, for TrajNet++'s Col-II: every agent seen in the window's observed
frames, with its true positions at the window's future frames. Host-side NumPy.

TrajNet++'s rule (``drop_post_obs``): every agent with a row in one of the ``f`` observed
frames, uncapped, not the K nearest a method sees. One present at fewer than two future
frames is left out (it can form no collision segment). Memory [W, M, p, 2], built a block of
windows at a time for large files."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd

from pfmap_jax.errors import DataError

_PAIR_BUDGET = 1 << 22  # (window, row) pairs expanded at once


class WindowOthers(NamedTuple):
    """The others of W windows (host NumPy); the valid others of a window come first."""

    scene: np.ndarray  # [W] object: file stem of each window
    start_frame: np.ndarray  # [W] int64: its first observed frame (the table's numbering)
    agent_id: np.ndarray  # [W, M] float64: the others' ids (NaN: padding)
    fut: np.ndarray  # [W, M, p, 2] float64: their world positions at the future frames (0 where absent)
    fut_mask: np.ndarray  # [W, M, p] bool: present at that frame

    @property
    def size(self) -> int:
        return len(self.start_frame)


class TrackIndex(NamedTuple):
    """One table sorted twice: by frame (which agents a frame holds) and by (agent, frame)
    (where an agent is at a frame). Built once per file by ``track_index``."""

    frames: np.ndarray  # [F] unique frame numbers, ascending
    agents: np.ndarray  # [A] unique agent ids (float64), ascending
    fptr: np.ndarray  # [F + 1] CSR over frames of the frame-major rows
    f_agent: np.ndarray  # [R] agent index of each frame-major row
    key: np.ndarray  # [R] agent index * F + frame index, ascending (agent-major rows)
    xy: np.ndarray  # [R, 2] float64 positions of the agent-major rows


def track_index(df: pd.DataFrame) -> TrackIndex:
    """``TrackIndex`` of a track table (columns frame, agent_id, x, y; one row per (frame, agent))."""
    frames, ti = np.unique(df["frame"].to_numpy(), return_inverse=True)
    agents, ai = np.unique(df["agent_id"].to_numpy(np.float64), return_inverse=True)
    ti, ai = ti.reshape(-1).astype(np.int64), ai.reshape(-1).astype(np.int64)
    F = len(frames)
    fo = np.argsort(ti, kind="stable")
    fptr = np.concatenate([[0], np.cumsum(np.bincount(ti, minlength=F))]).astype(np.int64)
    key = ai * F + ti
    ao = np.argsort(key, kind="stable")
    return TrackIndex(frames, agents, fptr, ai[fo], key[ao], df[["x", "y"]].to_numpy(np.float64)[ao])


def all_starts(ix: TrackIndex, f: int, p: int) -> np.ndarray:
    """Frame indices of every window of ``f + p`` consecutive frames of the file."""
    return np.arange(max(len(ix.frames) - f - p + 1, 0), dtype=np.int64)


def window_others(ix: TrackIndex, starts, f: int, p: int, *, name: str = "") -> WindowOthers:
    """The others of the windows starting at frame index ``starts`` [W] of ``ix.frames`` (each needs
    ``f + p`` frames, else a DataError); vectorised in blocks of ``_PAIR_BUDGET`` pairs."""
    starts = np.asarray(starts, np.int64).reshape(-1)
    F = len(ix.frames)
    if starts.size and (starts.min() < 0 or starts.max() + f + p > F):
        raise DataError(f"{name or 'window_others'}: a window needs {f + p} frames from its start; the file has {F}")
    parts, lo = [], 0
    while lo < len(starts):
        n_rows = ix.fptr[starts[lo:] + f] - ix.fptr[starts[lo:]]
        hi = lo + max(1, int(np.searchsorted(np.cumsum(n_rows), _PAIR_BUDGET, side="right")))
        parts.append(_block(ix, starts[lo:hi], f, p))
        lo = hi
    M = max([a.shape[1] for a, _, _ in parts] + [0])
    agent = np.full((len(starts), M), np.nan)
    fut = np.zeros((len(starts), M, p, 2))
    mask = np.zeros((len(starts), M, p), bool)
    lo = 0
    for a, xy, m in parts:
        hi = lo + len(a)
        agent[lo:hi, : a.shape[1]], fut[lo:hi, : a.shape[1]], mask[lo:hi, : a.shape[1]] = a, xy, m
        lo = hi
    return WindowOthers(np.full(len(starts), name, dtype=object), ix.frames[starts].astype(np.int64), agent, fut, mask)


def _block(ix: TrackIndex, s, f: int, p: int):
    """One block of windows -> (agent_id [Wb, Mb], fut [Wb, Mb, p, 2], mask [Wb, Mb, p])."""
    F, A = len(ix.frames), len(ix.agents)
    r0, r1 = ix.fptr[s], ix.fptr[s + f]  # frame-major rows of frames s .. s+f-1 are contiguous
    cnt = r1 - r0
    w = np.repeat(np.arange(len(s)), cnt)
    rows = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(r0, cnt)
    pair = np.unique(w * A + ix.f_agent[rows])  # (window, agent) once each, ascending
    pw, pa = pair // A, pair % A
    want = pa[:, None] * F + s[pw][:, None] + f + np.arange(p)  # [P, p] (agent, future frame) keys
    r = np.minimum(np.searchsorted(ix.key, want), len(ix.key) - 1)
    hit = ix.key[r] == want
    keep = hit.sum(axis=1) >= 2  # fewer than two common frames: no segment, never a collision
    pw, pa, r, hit = pw[keep], pa[keep], r[keep], hit[keep]
    first = np.searchsorted(pw, np.arange(len(s)))
    rank = np.arange(len(pw)) - first[pw]
    M = int(rank.max()) + 1 if len(pw) else 0
    agent = np.full((len(s), M), np.nan)
    fut = np.zeros((len(s), M, p, 2))
    mask = np.zeros((len(s), M, p), bool)
    agent[pw, rank] = ix.agents[pa]
    fut[pw, rank] = np.where(hit[..., None], ix.xy[r], 0.0)
    mask[pw, rank] = hit
    return agent, fut, mask


def concat_others(parts: list[WindowOthers]) -> WindowOthers:
    """Windows of several files as one ``WindowOthers`` (M padded to the largest)."""
    if not parts:
        raise DataError("concat_others: no windows")
    M = max(o.agent_id.shape[1] for o in parts)

    def pad(a, fill):
        w = [(0, 0)] * a.ndim
        w[1] = (0, M - a.shape[1])
        return np.pad(a, w, constant_values=fill)

    return WindowOthers(np.concatenate([o.scene for o in parts]), np.concatenate([o.start_frame for o in parts]),
                        np.concatenate([pad(o.agent_id, np.nan) for o in parts]),
                        np.concatenate([pad(o.fut, 0.0) for o in parts]),
                        np.concatenate([pad(o.fut_mask, False) for o in parts]))


def window_of(others: WindowOthers, scene, start_frame) -> np.ndarray:
    """[B] index into ``others`` of each (scene, start_frame) [B]; a DataError names one that it
    does not hold."""
    keys = pd.MultiIndex.from_arrays([np.asarray(others.scene, str), np.asarray(others.start_frame, np.int64)])
    want = pd.MultiIndex.from_arrays([np.asarray(scene, str), np.asarray(start_frame, np.int64)])
    idx = keys.get_indexer(want)
    if (idx < 0).any():
        i = int(np.flatnonzero(idx < 0)[0])
        raise DataError(f"no others for the window of {np.asarray(scene)[i]} at frame {np.asarray(start_frame)[i]}")
    return idx
