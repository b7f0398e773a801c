"""No recompilation (optax style): one compiled ``predict_chunk`` serves every batch size of
``PFMap.predict_local``, and one compiled tune step serves every step."""
from __future__ import annotations

import numpy as np

from pfmap_jax.data.database import from_batch
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.matching.candidates import matcher_for
from pfmap_jax.models.pfmap import ModelConfig, PFMap, predict_chunk
from pfmap_jax.params import MapConfig


def test_predict_local_compiles_predict_chunk_once_across_batch_sizes():
    window = WindowConfig(pred_len=8)
    queries = scene_batch("hotel", "test", window)
    db = from_batch(queries.take(np.arange(0, queries.size, 20)))  # any small real database
    # a chunk no other test uses, so the configuration is compiled here for the first time
    cfg = ModelConfig(map=MapConfig(horizon=8), chunk=24)
    model = PFMap(db, matcher_for(db), cfg=cfg, workers=1)
    before = predict_chunk._cache_size()
    a = model.predict_local(queries.take(np.arange(5)))  # one padded chunk
    first = predict_chunk._cache_size()
    b = model.predict_local(queries.take(np.arange(5, 45)))  # 40 rows: two chunks, the last padded
    assert first == before + 1
    assert predict_chunk._cache_size() == first
    assert a.shape == (5, 8, 2) and b.shape == (40, 8, 2)
    assert np.isfinite(a).all() and np.isfinite(b).all()
