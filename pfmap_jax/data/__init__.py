"""Stage: the data layer (host-side, NumPy and pandas; never run under ``jax.jit``).

  ``readers``   trajectory and obstacle files, the bundled ETH/UCY copy and its splits
  ``windows``   files -> padded ``types.Batch`` of query structures under a named protocol
  ``database``  the crowd database of a scene's training split (``types.Database``)

The bundled data lives beside this code, in ``eth_ucy/`` (package data). The core never
imports this layer; it reads the types of ``pfmap_jax.types``.
"""
from pfmap_jax.data.database import build_database, database_files, from_batch
from pfmap_jax.data.readers import (
    SCENES,
    bundled_obstacles,
    data_root,
    file_stem,
    read_obstacles,
    read_trajectories,
    split_files,
)
from pfmap_jax.data.windows import (
    PROTOCOLS,
    WindowConfig,
    concat,
    empty_batch,
    fingerprint,
    load_file,
    scene_batch,
    windows_from_frame,
)

__all__ = [
    "PROTOCOLS",
    "SCENES",
    "WindowConfig",
    "build_database",
    "bundled_obstacles",
    "concat",
    "data_root",
    "database_files",
    "empty_batch",
    "file_stem",
    "fingerprint",
    "from_batch",
    "load_file",
    "read_obstacles",
    "read_trajectories",
    "scene_batch",
    "split_files",
    "windows_from_frame",
]
