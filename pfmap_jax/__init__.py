"""pfmap_jax: personality-aware probabilistic-map trajectory prediction, in JAX.

    import pfmap_jax as pf
    window = pf.WindowConfig(pred_len=12)
    batch = pf.load_file("my_tracks.txt", window)          # host-side windows
    predict = pf.make_method("cvm", pf.Context(window=window))
    world_pred = predict(batch)                              # [B, p, 2]

Namespaces per stage (``docs/architecture.md``): ``pf.maps``, ``pf.path``, ``pf.matching``,
``pf.motion``, ``pf.models``, ``pf.data``, ``pf.methods``, ``pf.tune``, ``pf.harness``, each
imported on first use (pandas, tqdm and matplotlib load only where used)."""
import importlib

from pfmap_jax.errors import DataError
from pfmap_jax.grid import GridConfig
from pfmap_jax.params import MapConfig, MapParams, default_params
from pfmap_jax.types import Batch, to_local, to_world

_STAGES = ("data", "harness", "maps", "matching", "methods", "models", "motion", "path", "tune")
_LAZY = {  # name -> (module, attribute): imported on first use
    "Context": ("pfmap_jax.methods", "Context"),
    "ModelConfig": ("pfmap_jax.models.pfmap", "ModelConfig"),
    "PFMap": ("pfmap_jax.models.pfmap", "PFMap"),
    "WindowConfig": ("pfmap_jax.data.windows", "WindowConfig"),
    "available_methods": ("pfmap_jax.methods", "available"),
    "distance_to_target": ("pfmap_jax.path", "distance_to_target"),
    "evaluate": ("pfmap_jax.harness.evaluate", "evaluate"),
    "fingerprint": ("pfmap_jax.data.windows", "fingerprint"),
    "load_file": ("pfmap_jax.data.windows", "load_file"),
    "make_method": ("pfmap_jax.methods", "make"),
    "params_from_json": ("pfmap_jax.models.pfmap", "params_from_json"),
    "params_to_json": ("pfmap_jax.models.pfmap", "params_to_json"),
    "read_obstacles": ("pfmap_jax.data.readers", "read_obstacles"),
    "read_trajectories": ("pfmap_jax.data.readers", "read_trajectories"),
    "relax_batch": ("pfmap_jax.path", "relax_batch"),
    "scene_batch": ("pfmap_jax.data.windows", "scene_batch"),
    "split_files": ("pfmap_jax.data.readers", "split_files"),
    "summarize": ("pfmap_jax.harness.metrics", "summarize"),
    "windows_from_frame": ("pfmap_jax.data.windows", "windows_from_frame"),
    # internals, resolvable here but not part of the user API
    "map_chunks": ("pfmap_jax.threads", "map_chunks"),
    "predict_chunk": ("pfmap_jax.models.pfmap", "predict_chunk"),
}


def __getattr__(name: str):
    if name in _STAGES:
        value = importlib.import_module(f"pfmap_jax.{name}")
    elif name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
    else:
        raise AttributeError(f"module 'pfmap_jax' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_STAGES) | set(_LAZY))


__all__ = [
    "Batch",
    "Context",
    "DataError",
    "GridConfig",
    "MapConfig",
    "MapParams",
    "ModelConfig",
    "PFMap",
    "WindowConfig",
    "available_methods",
    "default_params",
    "distance_to_target",
    "evaluate",
    "fingerprint",
    "load_file",
    "make_method",
    "params_from_json",
    "params_to_json",
    "read_obstacles",
    "read_trajectories",
    "relax_batch",
    "scene_batch",
    "split_files",
    "summarize",
    "to_local",
    "to_world",
    "windows_from_frame",
]
