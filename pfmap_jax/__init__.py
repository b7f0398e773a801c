"""pfmap_jax: personality-aware probabilistic-map trajectory prediction, in JAX.

The names a user needs::

    import pfmap_jax as pf
    window = pf.WindowConfig(pred_len=12)
    batch = pf.load_file("my_tracks.txt", window)          # host-side windows
    predict = pf.make_method("cvm", pf.Context(window=window))
    world_pred = predict(batch)                              # [B, p, 2]
"""
from .evaluate import evaluate, scene_batch
from .grid import GridConfig
from .io import DataError, read_obstacles, read_trajectories, split_files
from .methods import Context, available as available_methods, make as make_method
from .metrics import summarize
from .model import ModelConfig, PFMap, params_from_json, params_to_json, predict_chunk
from .params import MapConfig, MapParams, default_params
from .path import distance_to_target, relax_batch
from .threads import map_chunks
from .types import Batch, to_local, to_world
from .windows import WindowConfig, fingerprint, load_file, windows_from_frame

__all__ = sorted(
    [
        "Batch",
        "Context",
        "DataError",
        "GridConfig",
        "MapConfig",
        "MapParams",
        "ModelConfig",
        "PFMap",
        "default_params",
        "distance_to_target",
        "map_chunks",
        "relax_batch",
        "params_from_json",
        "params_to_json",
        "predict_chunk",
        "WindowConfig",
        "available_methods",
        "evaluate",
        "fingerprint",
        "load_file",
        "make_method",
        "read_obstacles",
        "read_trajectories",
        "scene_batch",
        "split_files",
        "summarize",
        "to_local",
        "to_world",
        "windows_from_frame",
    ]
)
