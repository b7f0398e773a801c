"""Stage: the data layer (host-side NumPy and pandas; the core never imports it).

readers, parsing, ndjson, formats (``read_tracks``), rates (``to_model_rate``), writers,
textout, predictions, overlap (the self-matching guard), scenes (TrajNet++), windows
(``types.Batch``), others (Col-II), database (``types.Database``), gc, sites. The bundled data
is package data in ``eth_ucy/`` and ``gc/``."""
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
