"""Host-side windowing: trajectory files -> padded ``Batch`` of query structures.

Protocols: ``sgan`` (default, the Social-GAN loader) slides a window of ``f + p`` consecutive
frame numbers, stride 1, and counts it when at least two agents are present in all of them
(each a sample); ``single`` counts a lone agent too. Neighbours are the K nearest others at the
last observed step (per-step masks); ``Batch.nbr_fut`` holds their true futures for scoring
only. The history is the agent's last ``history_len`` positions up to its last observed frame."""
from __future__ import annotations

import dataclasses
import functools
import hashlib
from typing import Iterator

import numpy as np
import pandas as pd

from pfmap_jax.data.others import WindowOthers, all_starts, concat_others, track_index, window_others
from pfmap_jax.data.window_index import build_index, window_batch
from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.memo import IdentityCache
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


def windows_from_frame(
    df: pd.DataFrame, cfg: WindowConfig, *, name: str = "", obstacles=None, future: bool = True,
    context: bool = True,
) -> Batch:
    """All samples of one trajectory table under ``cfg.protocol``.

    Args:
      obstacles: ``(segments [S, 4], circles [C, 3])`` in world coordinates, or None.
      future: False is ``pfmap predict``'s mode: windows of the f observed frames only, a lone
        agent counts, ``fut`` zeros; an agent seen in fewer than f consecutive frames gets one
        front-padded sample ending at its last frame (``Batch.obs_steps`` its real steps).
      context: False fills only the own tracks (``window_batch``)."""
    ix = build_index(df, cfg, future=future, min_agents=PROTOCOLS[cfg.protocol], context=context)
    if ix is None:
        return empty_batch(cfg)
    return window_batch(ix, 0, len(ix.s_agent), cfg, name, obstacles, future, context=context)


def iter_windows(
    df: pd.DataFrame, cfg: WindowConfig, *, chunk: int = 65536, name: str = "", obstacles=None, future: bool = True,
    context: bool = True,
) -> Iterator[Batch]:
    """``windows_from_frame``'s samples as Batches of at most ``chunk`` (one empty batch if none);
    memory is the file's index plus one chunk."""
    if chunk < 1:
        raise DataError(f"chunk must be a positive number of samples, got {chunk}")
    ix = build_index(df, cfg, future=future, min_agents=PROTOCOLS[cfg.protocol], context=context)
    if ix is None:
        yield empty_batch(cfg)
        return
    B = len(ix.s_agent)
    for lo in range(0, B, chunk):
        yield window_batch(ix, lo, min(B, lo + chunk), cfg, name, obstacles, future, context=context)


def empty_batch(cfg: WindowConfig) -> Batch:
    """A batch with no samples and the shapes ``cfg`` fixes."""
    f, p, K, L = cfg.obs_len, cfg.pred_len, cfg.max_neighbours, cfg.history_len
    z = np.zeros
    return Batch(
        z((0, f, 2)), z((0, p, 2)), z(0, bool), z((0, K, f, 2)), z((0, K, f), bool),
        z((0, L, 2)), z((0, L), bool), z((0, L)), z((0, cfg.max_segments, 4)),
        z((0, cfg.max_segments), bool), z((0, cfg.max_circles, 3)), z((0, cfg.max_circles), bool),
        z((0, 2)), z((0, 2, 2)), np.zeros(0, dtype=object), z(0, np.int64), z(0), z(0, np.int64),
        z((0, K, p, 2)), z((0, K, p), bool),
    )


def concat(batches: list[Batch]) -> Batch:
    """Concatenate batches along B, padding S and C to the largest."""
    batches = [b for b in batches if b.size] or batches[:1]
    if len(batches) == 1:  # nothing to join (a copy of a large batch is hundreds of MB)
        return batches[0]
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


@functools.lru_cache(maxsize=32)
def scene_others(scene: str, part: str, window: WindowConfig) -> WindowOthers:
    """The others of every window of one scene's split (``others.window_others``: every agent
    seen in the observed frames, with its true futures), for TrajNet++'s Col-II (cached)."""
    f, p = window.obs_len, window.pred_len
    parts = []
    for path in split_files(scene, part):
        ix = track_index(read_trajectories(path))
        parts.append(window_others(ix, all_starts(ix, f, p), f, p, name=file_stem(path)))
    return concat_others(parts)


_PRINTS = IdentityCache(16)  # (scene, start_frame, agent_id) and the protocol -> hash


def fingerprint(batch: Batch, cfg: WindowConfig) -> str:
    """Short hash of the protocol and each sample's (scene, first frame, agent), kept for the last
    few batches by the identity of the three arrays."""
    src = (batch.scene, batch.start_frame, batch.agent_id)

    def make():
        h = hashlib.sha1(f"{cfg.protocol}|{cfg.obs_len}|{cfg.pred_len}|".encode())
        for s, fr, a in zip(*src):
            h.update(f"{s}:{int(fr)}:{float(a):g};".encode())
        return h.hexdigest()[:12]

    return _PRINTS.get(src, make, extra=(cfg.protocol, cfg.obs_len, cfg.pred_len))
