"""Best-of-k never loses to the method's own prediction: sample 0 is the prediction itself.

Scored through ``evaluate`` on a subsample of every scene's validation split, for every
method that samples, so the rule is checked where the tables are made (not only in the
predictor), per scene and per agent.
"""
from __future__ import annotations

import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data.windows import WindowConfig, scene_batch
from pfmap_jax.harness.evaluate import evaluate

SCENES = ["eth", "hotel", "univ", "zara1", "zara2"]


def _samplers():
    window = WindowConfig(pred_len=8)
    return [m for m in methods.available()
            if methods.make(m, methods.Context(window=window, scene="hotel")).can_sample]


def test_some_methods_sample():
    assert {"pfmap", "pfmap_plus", "simk"} <= set(_samplers())


def _check_best_of_k(scenes):
    samplers = _samplers()
    ev = evaluate(samplers, scenes, [8], part="val", max_samples=16, samples=4, progress=False)
    rows = ev.table.query("scene != 'avg'")
    assert sorted(set(rows.scene)) == sorted(scenes) and sorted(set(rows.method)) == sorted(samplers)
    cols = ["scene", "method", "ade", "min_ade_k", "fde", "min_fde_k"]
    assert (rows.min_ade_k <= rows.ade + 1e-9).all(), rows[cols]
    assert (rows.min_fde_k <= rows.fde + 1e-9).all(), rows[cols]


@pytest.mark.slow
def test_best_of_k_is_never_above_the_prediction_on_zara1():
    _check_best_of_k(["zara1"])  # where pfmap's samples missed its prediction


@pytest.mark.slow
def test_best_of_k_is_never_above_the_prediction_on_any_scene():
    _check_best_of_k(SCENES)


def test_sample_zero_is_the_prediction_and_the_rest_are_draws():
    window = WindowConfig(pred_len=8)
    batch = scene_batch("zara1", "val", window)
    batch = batch.take(np.arange(0, batch.size, 97))
    pr = methods.make("pfmap", methods.Context(window=window, scene="zara1"))
    fc = pr.predict(batch, samples=5, seed=3)
    np.testing.assert_array_equal(fc.samples[:, 0], fc.world)
    np.testing.assert_array_equal(fc.world, pr(batch))  # asking for samples leaves the prediction alone
    assert np.abs(fc.samples[:, 1:] - fc.world[:, None]).max(axis=(2, 3)).min() > 0  # draws, not copies
