"""Stage: the data layer (host-side, NumPy and pandas; never run under ``jax.jit``).

  ``readers``      obstacle maps, the bundled ETH/UCY copy and its splits, 4-column text files
  ``parsing``      the field checks and tokenisers every track format shares (text, CSV)
  ``ndjson``       TrajNet++ ndjson rows
  ``formats``      ``read_tracks``: text, headed CSV or ndjson -> ``Tracks`` (with the fps rules)
  ``rates``        the frame step, ``--fps`` checks and ``to_model_rate`` (resampling to 0.4 s)
  ``writers``      ndjson tracks, prediction CSV / ndjson (whole arrays or streamed in chunks)
  ``textout``      numeric columns to text bytes without a loop over rows (the writers' fast path)
  ``predictions``  prediction files read back for scoring
  ``overlap``      which bundled sequences a table's tracks come from (the self-matching guard)
  ``scenes``       TrajNet++ scenes: checked against the tracks, their windows and their truth
  ``windows``      tables -> padded ``types.Batch`` of query structures under a named protocol
  ``others``       the others of each window (every agent seen in its observed frames), for Col-II
  ``database``     the crowd database of a scene's training split (``types.Database``)

The bundled data lives beside this code, in ``eth_ucy/`` and ``gc/`` (package data). The core
never imports this layer; it reads the types of ``pfmap_jax.types``.
"""
from pfmap_jax.data.database import build_database, database_files, from_batch
from pfmap_jax.data.formats import FORMATS, Tracks, read_tracks
from pfmap_jax.data.overlap import bundled_overlap, overlap_counts
from pfmap_jax.data.predictions import read_predictions
from pfmap_jax.data.rates import RateInfo, check_fps, to_model_rate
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
    iter_windows,
    load_file,
    scene_batch,
    windows_from_frame,
)
from pfmap_jax.data.writers import write_ndjson, write_predictions_csv, write_predictions_ndjson

__all__ = [
    "FORMATS",
    "PROTOCOLS",
    "RateInfo",
    "SCENES",
    "Tracks",
    "WindowConfig",
    "build_database",
    "bundled_obstacles",
    "bundled_overlap",
    "check_fps",
    "concat",
    "data_root",
    "database_files",
    "empty_batch",
    "file_stem",
    "fingerprint",
    "from_batch",
    "iter_windows",
    "load_file",
    "overlap_counts",
    "read_obstacles",
    "read_predictions",
    "read_tracks",
    "read_trajectories",
    "scene_batch",
    "split_files",
    "to_model_rate",
    "windows_from_frame",
    "write_ndjson",
    "write_predictions_csv",
    "write_predictions_ndjson",
]
