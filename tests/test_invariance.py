"""End-to-end invariance of the map methods: rotate and translate a whole real scene, its
obstacles included, predict, map the predictions back; they must not move.

Everything is computed in each agent's own frame, so the float32 inputs of the jitted
stages are the same numbers in both scenes up to float64 rounding of the frame change
(~1e-14 m), which float32 almost never resolves. The exceptions docs/method.md names are
excluded: agents that never moved take the world axes as their heading. What remains may
differ only where a float32 value sits on a rounding edge: two matches whose Res tie to
float32 can swap ranks, a map cell or a path tie can flip, which moves a prediction by a
few centimetres (a candidate's share of eq. 14) or about a cell diagonal (0.28 m). The
scene, angle and shift are fixed, so the outcome is deterministic; the test allows at most
2% of the samples to move (by under ``TIE_M``) and requires the rest to agree to
``ATOL_M``. Measured when written: 1 of 384 samples moved for ``pfmap`` (2 cm: two of its
matches tie in Res at float32 and swap ranks, which moves Sim-k by 5 cm too), none for
``pfmap_plus``; the others agreed to 1e-12 m.
"""
from __future__ import annotations

import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, windows_from_frame

ANGLE = 2.1  # radians
SHIFT = np.array([123.4, -56.7])  # metres
ATOL_M = 1e-5
TIE_M = 0.3
WINDOW = WindowConfig(pred_len=8)


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def scenes():
    """hotel's test file (it has obstacles) as recorded and moved; every 4th sample."""
    path = split_files("hotel", "test")[0]
    df = read_trajectories(path)
    segs, circs = bundled_obstacles(file_stem(path))
    assert len(segs) + len(circs) > 0  # the obstacles take part
    R = _rot(ANGLE)
    moved = df.copy()
    moved[["x", "y"]] = df[["x", "y"]].to_numpy() @ R.T + SHIFT
    m_segs = (segs.reshape(-1, 2, 2) @ R.T + SHIFT).reshape(-1, 4)
    m_circs = np.concatenate([circs[:, :2] @ R.T + SHIFT, circs[:, 2:]], axis=1)
    stem = file_stem(path)
    b0 = windows_from_frame(df, WINDOW, name=stem, obstacles=(segs, circs))
    b1 = windows_from_frame(moved, WINDOW, name=stem, obstacles=(m_segs, m_circs))
    idx = np.arange(0, b0.size, 4)
    b0, b1 = b0.take(idx), b1.take(idx)
    np.testing.assert_array_equal(b0.start_frame, b1.start_frame)
    np.testing.assert_array_equal(b0.agent_id, b1.agent_id)
    return b0, b1


def _moved_ever(b) -> np.ndarray:
    """[B] bool: the agent has a heading of its own (docs/method.md: else the world axes)."""
    own = np.linalg.norm(b.obs[:, -1] - b.obs[:, 0], axis=-1) >= WINDOW.min_move
    step = np.linalg.norm(np.diff(b.hist, axis=1), axis=-1) >= WINDOW.min_move
    return own | (step & b.hist_mask[:, 1:] & b.hist_mask[:, :-1]).any(axis=1)


@pytest.mark.parametrize("name", ["pfmap", "pfmap_plus"])
def test_predictions_follow_a_rigid_motion_of_the_scene(scenes, name):
    b0, b1 = scenes
    predict = methods.make(name, methods.Context(window=WINDOW, scene="hotel"))
    p0, p1 = predict(b0), predict(b1)
    back = (p1 - SHIFT) @ _rot(ANGLE)  # R^T (y - t), row vectors
    keep = _moved_ever(b0)
    assert keep.sum() >= 0.8 * keep.size  # hotel has many agents standing still
    err = np.abs(back - p0).max(axis=(1, 2))[keep]  # [B] metres
    moved = err > ATOL_M
    assert moved.sum() <= 0.02 * keep.sum(), (name, int(moved.sum()), np.sort(err)[-5:])
    assert err.max() < TIE_M, (name, float(err.max()))
