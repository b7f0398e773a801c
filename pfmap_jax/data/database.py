"""The crowd database (section 3.1): one structure per training window. Host-side.

A structure (one row of a ``types.Database``) is a training window's central agent's observed
track, its neighbours' (at most K) and its true future, in its own agent frame, plus the
similarity descriptor (``matching.similarity``); obstacles are not stored. ``scene`` builds
from the scene's training split (``scene=None``: every bundled training file, ``pfmap
predict``'s); ``exclude`` drops sequences (the self-matching guard). The windows are always
the ``sgan`` ones, so the scoring protocol never changes what the methods know."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from pfmap_jax.data.readers import data_root, file_stem, split_files
from pfmap_jax.data.windows import WindowConfig, empty_batch, load_file
from pfmap_jax.errors import DataError
from pfmap_jax.matching import similarity
from pfmap_jax.types import Database


def database_files(scene: str | None, part: str = "train", exclude=frozenset()) -> list:
    """Files a database is built from (see the module docstring), less those of the
    sequences in ``exclude``."""
    if part not in ("train", "val"):
        raise DataError(f"a database is built from 'train' (or 'val' for tuning), not {part!r}")
    if scene is None:
        files = sorted((data_root() / part).glob("*.txt"))
        if not files:
            raise DataError(f"{data_root() / part}: no bundled {part} files")
    else:
        files = split_files(scene, part)
    kept = [p for p in files if file_stem(p) not in exclude]
    if not kept:
        raise DataError(f"no bundled {part} files left once {', '.join(sorted(exclude))} are excluded")
    return kept


@functools.lru_cache(maxsize=64)
def _windows(path: str, window: WindowConfig):
    return load_file(path, window)


# the Batch fields a database keeps (or checks): joining only these skips copying every training
# window's neighbour futures, history and obstacles (about three quarters of a batch's bytes)
_FIELDS = ("obs", "fut", "fut_known", "nbr", "nbr_mask", "scene", "start_frame", "agent_id")


def from_batch(batch, desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig()) -> Database:
    """Database of the samples of a ``Batch`` (host-side; futures must be known)."""
    return _from_fields(desc_cfg, **{f: getattr(batch, f) for f in _FIELDS})


def _from_fields(desc_cfg, *, obs, fut, fut_known, nbr, nbr_mask, scene, start_frame, agent_id) -> Database:
    if len(obs) and not np.all(fut_known):
        raise DataError("database structures need their true futures")
    desc = np.asarray(similarity.descriptors(obs, nbr, nbr_mask, cfg=desc_cfg), np.float32) if len(obs) else np.zeros(
        (0, similarity.descriptor_dim(obs.shape[1], desc_cfg)), np.float32
    )
    return Database(
        descriptor=desc,
        obs=np.asarray(obs, np.float32),
        nbr=np.asarray(nbr, np.float32),
        nbr_mask=np.asarray(nbr_mask, bool),
        fut=np.asarray(fut, np.float32),
        scene=np.asarray(scene, dtype=object),
        start_frame=np.asarray(start_frame, np.int64),
        agent_id=np.asarray(agent_id),
    )


DATABASE_PROTOCOL = "sgan"


def database_window(window: WindowConfig) -> WindowConfig:
    """The windowing a database is built with: ``window`` under the ``sgan`` protocol."""
    if window.protocol == DATABASE_PROTOCOL:
        return window
    return dataclasses.replace(window, protocol=DATABASE_PROTOCOL)


def build_database(scene: str | None, window: WindowConfig, part: str = "train",
                   desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig(), *,
                   exclude=frozenset()) -> Database:
    """One structure per window of the scene's training split (``part``), cached in-process by the
    list of files (module docstring)."""
    files = tuple(str(p) for p in database_files(scene, part, frozenset(exclude)))
    return _build(files, database_window(window), desc_cfg)


@functools.lru_cache(maxsize=32)
def _build(files: tuple, window: WindowConfig, desc_cfg: similarity.DescriptorConfig) -> Database:
    """``build_database`` for an sgan ``window``, cached on its positional arguments."""
    batches = [b for b in (_windows(p, window) for p in files) if b.size]
    if len(batches) <= 1:
        return from_batch(batches[0] if batches else empty_batch(window), desc_cfg)
    return _from_fields(desc_cfg, **{f: np.concatenate([getattr(b, f) for b in batches]) for f in _FIELDS})
