"""Synthetic tracker noise: a split's windows with Gaussian noise on every position (one
``N(0, sigma^2)`` draw per row and coordinate, seeded per file and sigma, before windowing),
scored against the clean futures; the noisy file has exactly the clean file's windows."""
from __future__ import annotations

import functools
import zlib

import numpy as np

from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, concat, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.types import Batch, to_local, to_world


def noisy_frame(df, sigma: float, seed: int):
    """``df`` (frame, agent_id, x, y) with independent Gaussian noise of ``sigma`` metres on x and y."""
    if sigma == 0:
        return df
    rng = np.random.default_rng(seed)
    out = df.copy()
    noise = rng.normal(0.0, sigma, (len(df), 2))
    out["x"] = df["x"].to_numpy() + noise[:, 0]
    out["y"] = df["y"].to_numpy() + noise[:, 1]
    return out


def file_seed(stem: str, sigma: float, seed: int = 0) -> int:
    """A seed fixed by the file, the noise level and ``seed`` (stable across runs and machines)."""
    return zlib.crc32(f"{stem}:{sigma:.6f}:{seed}".encode())


@functools.lru_cache(maxsize=48)
def noisy_scene_batch(scene: str, part: str, window: WindowConfig, sigma: float, seed: int = 0):
    """(noisy Batch, clean world futures [B, p, 2]) of one scene's split at noise ``sigma``."""
    batches, truths = [], []
    for path in split_files(scene, part):
        stem = file_stem(path)
        df = read_trajectories(path)
        obst = bundled_obstacles(stem)
        clean = windows_from_frame(df, window, name=stem, obstacles=obst)
        noisy = windows_from_frame(noisy_frame(df, sigma, file_seed(stem, sigma, seed)), window, name=stem,
                                   obstacles=obst)
        if not (np.array_equal(clean.agent_id, noisy.agent_id) and np.array_equal(clean.start_frame,
                                                                                   noisy.start_frame)):
            raise DataError(f"{stem}: noisy windows differ from the clean ones")
        truth = to_world(clean.fut, clean.origin, clean.rotation)
        batches.append(noisy._replace(fut=to_local(truth, noisy.origin, noisy.rotation)))
        truths.append(truth)
    return concat(batches), np.concatenate(truths)


def subsample(batch: Batch, truth, stride: int):
    """Every ``stride``-th window of (batch, truth)."""
    idx = np.arange(0, batch.size, stride)
    return batch.take(idx), truth[idx]
