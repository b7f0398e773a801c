"""Leakage guard: every registered method ignores the futures of the batch it predicts."""
import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig, scene_batch


@pytest.mark.parametrize("name", sorted(methods.available()))
def test_futures_are_never_read(name):
    window = WindowConfig(pred_len=8)
    batch = scene_batch("hotel", "test", window)
    batch = batch.take(np.arange(0, batch.size, max(1, batch.size // 24))[:24])
    predictor = methods.make(name, methods.Context(window=window, scene="hotel"))
    clean = predictor(batch)
    rng = np.random.default_rng(0)
    noisy = batch._replace(fut=rng.normal(scale=5.0, size=batch.fut.shape))
    np.testing.assert_array_equal(predictor(noisy), clean)
    assert np.isfinite(clean).all()
