"""The crowd database (section 3.1): one trajectory database structure per training window.

A structure (one row of a ``types.Database``) is a sample of the training windows
(``windows.load_file``): the central agent's observed track, its neighbours' observed
tracks (masked, at most K), and its true future, all in the structure's own agent frame,
plus the similarity descriptor (``matching.similarity``). Obstacles are not part of the descriptor (the bundled obstacle maps
cover only two scenes) and are not stored.

Which data joins (leave-one-out): ``build_database(scene, ...)`` uses the files of the
scene's **training** split (``readers.split_files(scene, "train")``), so the test scene never
contributes. The validation split does **not** join the database: it is kept for tuning
(``part="val"`` builds a database from it, for experiments only). ``scene=None`` uses
every bundled training file (``data_root()/"train"/*.txt``); that is the database of
``pfmap predict``. ``exclude`` names sequences (``biwi_hotel``...) whose files leave it: the
self-matching guard of ``pfmap predict`` (a file holding the tracks of a bundled sequence is
predicted from the other sequences only). All bundled training files but ``biwi_hotel``'s are
exactly the hotel scene's leave-one-out training split, and the two share one cached database.

Protocol: the database is always built from the ``sgan`` windows (at least two fully present
agents), whatever ``window.protocol`` says. The scoring protocol (``--protocol single``)
chooses which windows are *scored*; it must not change what the methods know, so a
``single`` evaluation matches against the same structures as an ``sgan`` one.

Host-side module: file I/O and NumPy; the descriptor is computed by the jitted
``matching.similarity.descriptors``.
"""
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


def build_database(
    scene: str | None,
    window: WindowConfig,
    part: str = "train",
    desc_cfg: similarity.DescriptorConfig = similarity.DescriptorConfig(),
    *,
    exclude=frozenset(),
) -> Database:
    """One structure per window of the scene's training split (cached in-process).

    ``scene=None``: all bundled training files. The validation split never joins the
    training database (``part="val"`` builds the validation one, for tuning only). The
    windows are the ``sgan`` ones whatever ``window.protocol`` is (module docstring).
    ``exclude``: sequence stems whose files leave it. Cached by the list of files, so two
    ways of naming the same files share one database.
    """
    files = tuple(str(p) for p in database_files(scene, part, frozenset(exclude)))
    return _build(files, database_window(window), desc_cfg)


@functools.lru_cache(maxsize=32)
def _build(files: tuple, window: WindowConfig, desc_cfg: similarity.DescriptorConfig) -> Database:
    """``build_database`` for an sgan ``window``, cached on its positional arguments."""
    batches = [b for b in (_windows(p, window) for p in files) if b.size]
    if len(batches) <= 1:
        return from_batch(batches[0] if batches else empty_batch(window), desc_cfg)
    return _from_fields(desc_cfg, **{f: np.concatenate([getattr(b, f) for b in batches]) for f in _FIELDS})
