"""ADE, FDE and the GLMP success rates, computed by hand on a tiny case."""
import numpy as np
import pytest

from pfmap_jax.harness.evaluate import average_rows
from pfmap_jax.harness.metrics import SUCCESS_RADIUS, SUCCESS_STEP, errors, summarize


def _tiny():
    """Three samples of 4 steps; per-step errors (0, .5, .7, 2), (.5, 0, 1, .5), (0, 0, .8, .8)."""
    truth = np.zeros((3, 4, 2))
    truth[0, :, 0] = [0.0, 1.0, 2.0, 3.0]
    off = np.array([
        [[0.0, 0.0], [0.0, 0.5], [0.0, 0.7], [0.0, 2.0]],
        [[0.3, 0.4], [0.0, 0.0], [0.6, 0.8], [0.3, 0.4]],
        [[0.0, 0.0], [0.0, 0.0], [0.8, 0.0], [0.8, 0.0]],  # exactly on the 0.8 m threshold
    ])
    return truth + off, truth


def test_errors_and_summary_by_hand():
    pred, truth = _tiny()
    np.testing.assert_allclose(errors(pred, truth), [[0, 0.5, 0.7, 2], [0.5, 0, 1, 0.5], [0, 0, 0.8, 0.8]], atol=1e-12)
    assert (SUCCESS_RADIUS, SUCCESS_STEP) == (0.8, 3)
    s = summarize(pred, truth)
    assert s["n"] == 3
    assert s["ade"] == pytest.approx((0 + 0.5 + 0.7 + 2 + 0.5 + 0 + 1 + 0.5 + 0 + 0 + 0.8 + 0.8) / 12)
    assert s["fde"] == pytest.approx((2 + 0.5 + 0.8) / 3)
    # step 3 (1.2 s): 0.7 < 0.8 succeeds, 1.0 fails, exactly 0.8 fails (strictly under)
    assert s["success_1_2s"] == pytest.approx(1 / 3)
    # final step: 2 fails, 0.5 succeeds, 0.8 fails
    assert s["success_final"] == pytest.approx(1 / 3)


def test_short_horizon_and_empty():
    pred, truth = _tiny()
    s = summarize(pred[:, :2], truth[:, :2])  # p = 2 < step 3: the last step stands in
    assert s["success_1_2s"] == s["success_final"] == 1.0  # errors .5, 0, 0 at the last step
    e = summarize(np.zeros((0, 4, 2)), np.zeros((0, 4, 2)))
    assert e["n"] == 0 and all(np.isnan(e[k]) for k in ("ade", "fde", "success_1_2s", "success_final"))


def test_average_is_the_mean_of_scene_figures_not_of_samples():
    rows = [
        {"scene": "a", "method": "m", "horizon": 12, "n": 1, "ade": 1.0, "fde": 2.0, "success_1_2s": 0.0,
         "success_final": 1.0},
        {"scene": "b", "method": "m", "horizon": 12, "n": 99, "ade": 3.0, "fde": 4.0, "success_1_2s": 1.0,
         "success_final": 0.0},
    ]
    (avg,) = average_rows(rows)
    assert avg == {"scene": "avg", "method": "m", "horizon": 12, "n": 100, "ade": 2.0, "fde": 3.0,
                   "success_1_2s": 0.5, "success_final": 0.5}
