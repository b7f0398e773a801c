"""Host-side inputs of the per-query stages, for the batch-layout equality tests
(``test_batch_maps.py``, ``test_batch_path.py``).

``synthetic(scene)``: a scene's real test queries (observations, neighbours, history,
obstacles; pred_len 12) with candidate futures made without a database: the query's constant
velocity turned and scaled per candidate, some candidates masked. No matcher is built, so the
default tests stay fast; the maps and paths these give are as varied as real ones (walls,
obstacle slots, long and short paths, destinations outside the grid).

``matched(scene, method)``: the same queries with the candidates the shipped ``pfmap`` model
matches, and that model's parameters and configuration; ``method="pfmap_plus"`` means the
former pfmap_plus, ``pfmap`` with ``methods.pfmap.PLUS_OPTIONS`` (the shortcut path; today's
``pfmap_plus`` is ``motion_model``). Slow: builds the leave-one-out database.

Both return ``(params, cfg, q, cand, cand_mask)``: q a ``Query`` of NumPy arrays [B, ...],
cand [B, k, p, 2] float32, cand_mask [B, k] bool.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.methods import Context
from pfmap_jax.methods.pfmap import PLUS_OPTIONS, model_from_context
from pfmap_jax.models.pfmap import ModelConfig
from pfmap_jax.params import MapConfig, default_params
from pfmap_jax.types import Query, query_arrays

PRED_LEN = 12
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
METHODS = ("pfmap", "pfmap_plus")


def _numpy_query(batch) -> Query:
    return Query(*(np.asarray(x) for x in query_arrays(batch)))


def method_config(method: str) -> ModelConfig:
    """The map and path settings of ``pfmap`` / ``pfmap_plus`` (``methods.pfmap``) that the
    jitted stages read; the matching options act on the candidates only."""
    cfg = ModelConfig(map=MapConfig(horizon=PRED_LEN))
    if method == "pfmap_plus":
        cfg = dataclasses.replace(cfg, path_smoothing="shortcut",
                                  map=dataclasses.replace(cfg.map, dcs_rule="recent", dcs_steps=1))
    return cfg


@functools.lru_cache(maxsize=None)
def _scene(scene: str):
    return scene_batch(scene, "test", WindowConfig(pred_len=PRED_LEN))


def synthetic(scene: str = "hotel", method: str = "pfmap", n: int | None = None, seed: int = 0):
    """Real queries, synthetic candidates (see the module docstring); the first n queries."""
    batch = _scene(scene)
    if n is not None:
        batch = batch.take(np.arange(min(n, batch.size)))
    cfg = method_config(method)
    k, p = cfg.map.n_candidates, PRED_LEN
    rng = np.random.default_rng(seed)
    vel = batch.obs[:, -1] - batch.obs[:, -2]  # [B, 2] agent frame: along +x mostly
    ang = rng.uniform(-0.8, 0.8, (batch.size, k))
    scale = rng.uniform(0.3, 1.8, (batch.size, k))
    c, s = np.cos(ang), np.sin(ang)
    v = np.stack([c * vel[:, None, 0] - s * vel[:, None, 1], s * vel[:, None, 0] + c * vel[:, None, 1]], -1)
    t = np.arange(1, p + 1)[None, None, :, None]
    cand = (t * (scale[..., None] * v)[:, :, None, :]).astype(np.float32)  # [B, k, p, 2]
    mask = rng.random((batch.size, k)) < 0.85
    mask[:, 0] |= rng.random(batch.size) < 0.9  # mostly at least one
    cand = np.where(mask[..., None, None], cand, 0.0).astype(np.float32)
    return default_params(), cfg, _numpy_query(batch), cand, mask


def matched(scene: str, method: str):
    """Real queries with the shipped model's matched candidates, params and config."""
    window = WindowConfig(pred_len=PRED_LEN)
    batch = _scene(scene)
    opts = PLUS_OPTIONS if method == "pfmap_plus" else ()
    model = model_from_context(Context(window=window, scene=scene, options=opts), "pfmap")
    cand, cand_mask, _ = model.candidates(batch)
    return model.params, model.cfg, _numpy_query(batch), np.asarray(cand, np.float32), np.asarray(cand_mask)
