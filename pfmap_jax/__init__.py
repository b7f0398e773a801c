"""pfmap_jax: personality-aware probabilistic-map trajectory prediction, in JAX.

The names a user needs::

    import pfmap_jax as pf
    window = pf.WindowConfig(pred_len=12)
    batch = pf.load_file("my_tracks.txt", window)          # host-side windows
    predict = pf.make_method("cvm", pf.Context(window=window))
    world_pred = predict(batch)                              # [B, p, 2]

Everything else lives in a namespace per pipeline stage (``docs/architecture.md``):
``pf.maps``, ``pf.path``, ``pf.matching`` (kernels), ``pfmap_jax.models``, ``pf.data``,
``pf.methods``, ``pf.tune`` and ``pf.harness``.
"""
from pfmap_jax import data, harness, maps, matching, methods, path, tune  # noqa: F401  (the namespaces)
from pfmap_jax.data.readers import read_obstacles, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, fingerprint, load_file, scene_batch, windows_from_frame
from pfmap_jax.errors import DataError
from pfmap_jax.grid import GridConfig
from pfmap_jax.harness.evaluate import evaluate
from pfmap_jax.harness.metrics import summarize
from pfmap_jax.methods import Context, available as available_methods, make as make_method
from pfmap_jax.models.pfmap import ModelConfig, PFMap, params_from_json, params_to_json
from pfmap_jax.params import MapConfig, MapParams, default_params
from pfmap_jax.path import distance_to_target, relax_batch
from pfmap_jax.types import Batch, to_local, to_world

# Kept importable under their old top-level names, but not part of the user API: they
# live in their stages' namespaces (``pfmap_jax.threads``, ``pfmap_jax.models``).
from pfmap_jax.models.pfmap import predict_chunk  # noqa: F401  (pfmap_jax.models.pfmap.predict_chunk)
from pfmap_jax.threads import map_chunks  # noqa: F401  (pfmap_jax.threads.map_chunks)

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
