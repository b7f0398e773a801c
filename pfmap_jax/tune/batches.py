"""Training and validation queries of a tuning run, with leave-one-out candidates. Host-side.

Training queries are windows of the scene's TRAINING split (subsampled); their
candidates come from the training database with the query's own data left out
(``exclude``): ``"file"`` (default) matches each query against the structures of the
*other* training files only -- the condition of the test, where the test scene never
joins the database, so the tuned weights learn how far to trust candidates of test-time
quality (same-file matches include the agent's own overlapping windows and its group
mates', which are near copies of its future); ``"structure"`` drops only the query's own
structure (match k + 1, drop the entry with the same (scene, start_frame, agent_id)).
Candidates do not depend on the tuned weights, so they are computed once. Validation
candidates come from the training database under the same ``exclude`` rule: with
"file", a query of ``students001_val`` is not matched against ``students001_train``
(the same sequence, minutes apart), so validation sees candidates of test-time quality
too; with "structure" the validation structures are not in the database anyway. The test
split is never read.

``scene`` may be a tuple of scenes (``POOLED`` = all five): the union of their training
files, validated on the union of their validation files. Note that the union of the five
training splits holds the training portion of every sequence, i.e. part of each test
file (``biwi_eth_train.txt`` is a part of ``all/biwi_eth.txt``): pooled weights are not
leakage-free for any test scene (reported as such).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pfmap_jax.data.database import build_database, from_batch
from pfmap_jax.data.readers import SCENES, split_files
from pfmap_jax.data.windows import WindowConfig, concat, load_file, scene_batch
from pfmap_jax.errors import DataError, check_choice
from pfmap_jax.matching import similarity
from pfmap_jax.matching.candidates import matcher_for, rows_without
from pfmap_jax.matching.index import match
from pfmap_jax.models.pfmap import ModelConfig
from pfmap_jax.types import Batch, Database, Query, query_arrays

POOLED = tuple(SCENES)
EXCLUDE_RULES = ("file", "structure")


class TuneBatch(NamedTuple):
    """A (mini)batch of training queries; every leaf has a leading [B]."""

    q: Query  # [B, ...]
    cand: jax.Array  # [B, k, p, 2]
    cand_mask: jax.Array  # [B, k] bool
    fut: jax.Array  # [B, p, 2] true future, agent frame

    def take(self, idx) -> "TuneBatch":
        return jax.tree.map(lambda a: a[idx], self)

    @property
    def size(self) -> int:
        return int(self.fut.shape[0])


def loo_candidates(batch: Batch, db: Database, k: int, *, exclude: str = "file", mode: str = "fast"):
    """Candidates of training queries with their own data left out (host-side).

    batch: queries (training windows, or validation windows of the same sequences).
    Returns (cand [B, k, p, 2] agent frames, zeros where masked; cand_mask [B, k];
    idx [B, k] rows of ``db``, -1 where masked). ``exclude``: "file" or "structure"
    (module doc).
    """
    check_choice("exclude", exclude, EXCLUDE_RULES)
    B = batch.size
    idx = np.full((B, k), -1, np.int64)
    desc = np.asarray(similarity.batch_descriptors(batch), np.float32) if B else None
    if exclude == "file":
        for stem in np.unique(batch.scene):
            qrows = np.flatnonzero(batch.scene == stem)
            rows = rows_without(db, stem)
            if rows.size == 0:
                continue
            m = matcher_for(db, without=stem)
            r = np.asarray(match(m, desc[qrows], k, mode).idx)  # rows of the sub-database
            idx[qrows] = np.where(r >= 0, rows[np.maximum(r, 0)], -1)
    elif B:
        r = np.asarray(match(matcher_for(db), desc, k + 1, mode).idx)
        safe = np.maximum(r, 0)
        self_ = ((db.scene[safe] == batch.scene[:, None]) & (db.start_frame[safe] == batch.start_frame[:, None])
                 & (db.agent_id[safe] == batch.agent_id[:, None]))
        keep = (r >= 0) & ~self_
        order = np.argsort(~keep, axis=1, kind="stable")[:, :k]  # kept entries first, in rank order
        idx = np.where(np.take_along_axis(keep, order, axis=1), np.take_along_axis(r, order, axis=1), -1)
    mask = idx >= 0
    cand = np.where(mask[..., None, None], db.fut[np.maximum(idx, 0)], 0.0).astype(np.float32)
    return cand, mask, idx


def _to_tune(batch: Batch, cand, cand_mask) -> TuneBatch:
    return TuneBatch(
        q=query_arrays(batch),
        cand=jnp.asarray(cand, jnp.float32),
        cand_mask=jnp.asarray(cand_mask, bool),
        fut=jnp.asarray(batch.fut, jnp.float32),
    )


def _subsample(batch: Batch, n: int | None, rng) -> Batch:
    if n is None or n >= batch.size:
        return batch
    return batch.take(np.sort(rng.choice(batch.size, n, replace=False)))


def scene_tuple(scene) -> tuple:
    """One scene name or several -> a tuple of known scene names (one-line DataError if not)."""
    scenes = (scene,) if isinstance(scene, str) else tuple(scene)
    for s in scenes:
        if s not in SCENES:
            raise DataError(f"unknown scene {s!r}; choose from {', '.join(SCENES)}")
    return scenes


def _part(scenes: tuple, part: str, window: WindowConfig) -> Batch:
    """Windows of one split ('train' or 'val', never 'test') of one scene or a union."""
    if part not in ("train", "val"):
        raise DataError(f"tuning reads 'train' and 'val' only, not {part!r}")
    if len(scenes) == 1:
        return scene_batch(scenes[0], part, window)
    files = sorted({str(p) for s in scenes for p in split_files(s, part)})
    return concat([load_file(p, window) for p in files])


def _database(scenes: tuple, window: WindowConfig, train: Batch) -> Database:
    if len(scenes) == 1:
        return build_database(scenes[0], window)  # the model's own database (cached)
    return from_batch(train)


def prepare(scene, cfg: ModelConfig, *, n_train: int | None = 2000, n_val: int | None = 1000,
            exclude: str = "file", seed: int = 0) -> tuple[TuneBatch, TuneBatch]:
    """(train, val) TuneBatches of a scene (or tuple of scenes): subsampled, candidates
    precomputed from the training database under ``exclude``. Never reads 'test'."""
    scenes = scene_tuple(scene)
    window = WindowConfig(pred_len=cfg.map.horizon)
    rng = np.random.default_rng(seed)
    k = cfg.map.n_candidates
    train_all = _part(scenes, "train", window)
    db = _database(scenes, window, train_all)
    tr = _subsample(train_all, n_train, rng)
    cand, mask, _ = loo_candidates(tr, db, k, exclude=exclude, mode=cfg.match_mode)
    va = _subsample(_part(scenes, "val", window), n_val, rng)
    vc, vm, _ = loo_candidates(va, db, k, exclude=exclude, mode=cfg.match_mode)
    return _to_tune(tr, cand, mask), _to_tune(va, vc, vm)
