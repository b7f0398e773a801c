"""End-to-end invariance of the map methods: rotate and translate a whole real scene, its
obstacles included, predict, map the predictions back; they must not move by more than the
1 cm the models promise.

Everything is computed in each agent's own frame, so the float32 inputs of the jitted
stages are the same numbers in both scenes up to float64 rounding of the frame change
(~1e-14 m), which float32 almost never resolves. The heading rule (docs/method.md): the
observed displacement, else the last real displacement of the longer history, else (an
agent that never moved) the world axes. So every agent follows a translation; an agent with
a heading of its own follows a rotation; an agent that never moved keeps the world axes, and
its prediction under a rotation is that of its own inputs turned by the rotation.

pfmap's one exception, named and checked: a neighbour abreast of the agent at its last
observed step (projection on its heading 0 to 1e-12 m) is in front or behind as float
rounding of the frame change decides; for an agent standing still its influence then jumps
between 0 and 1 (eqs. 1-2), which changes the matching descriptor. Measured when written: 1 of
the 384 samples with a heading (a standing agent with a neighbour abreast: 42 Res of
descriptor, 2 cm of prediction). A sample may exceed 1 cm only with a neighbour abreast, at
most 2 of them. pfmap_plus (no neighbours in its matching) moved by under 1e-12 m.
"""
from __future__ import annotations

import numpy as np
import pytest

from pfmap_jax import methods
from pfmap_jax.data.readers import bundled_obstacles, file_stem, read_trajectories, split_files
from pfmap_jax.data.windows import WindowConfig, windows_from_frame

ANGLE = 2.1  # radians
SHIFT = np.array([123.4, -56.7])  # metres
TOL_M = 0.01  # what the models promise under a rigid motion of the scene
WINDOW = WindowConfig(pred_len=8)
# the fields of a Batch in the agent frame: (name, how many (x, y) pairs lead its last axis)
_LOCAL = (("obs", 1), ("fut", 1), ("nbr", 1), ("hist", 1), ("seg", 2), ("circ", 1), ("nbr_fut", 1))


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _moved(df, segs, circs, R, t, stem):
    m = df.copy()
    m[["x", "y"]] = df[["x", "y"]].to_numpy() @ R.T + t
    m_segs = (segs.reshape(-1, 2, 2) @ R.T + t).reshape(-1, 4)
    m_circs = np.concatenate([circs[:, :2] @ R.T + t, circs[:, 2:]], axis=1)
    return windows_from_frame(m, WINDOW, name=stem, obstacles=(m_segs, m_circs))


@pytest.fixture(scope="module")
def scenes():
    """hotel's test file (it has obstacles) as recorded, rotated and shifted, and only shifted;
    every 4th sample."""
    path = split_files("hotel", "test")[0]
    df = read_trajectories(path)
    segs, circs = bundled_obstacles(file_stem(path))
    assert len(segs) + len(circs) > 0  # the obstacles take part
    stem = file_stem(path)
    b0 = windows_from_frame(df, WINDOW, name=stem, obstacles=(segs, circs))
    b1 = _moved(df, segs, circs, _rot(ANGLE), SHIFT, stem)
    b2 = _moved(df, segs, circs, np.eye(2), SHIFT, stem)
    idx = np.arange(0, b0.size, 4)
    b0, b1, b2 = b0.take(idx), b1.take(idx), b2.take(idx)
    for b in (b1, b2):
        np.testing.assert_array_equal(b0.start_frame, b.start_frame)
        np.testing.assert_array_equal(b0.agent_id, b.agent_id)
    return b0, b1, b2


def _own_heading(b) -> np.ndarray:
    """[B] bool: the agent has a heading of its own (observed, or from its history)."""
    own = np.linalg.norm(b.obs[:, -1] - b.obs[:, 0], axis=-1) >= WINDOW.min_move
    step = np.linalg.norm(np.diff(b.hist, axis=1), axis=-1) >= WINDOW.min_move
    return own | (step & b.hist_mask[:, 1:] & b.hist_mask[:, :-1]).any(axis=1)


def _turned_inputs(b, R, rows):
    """``b`` with the agent-frame inputs of ``rows`` turned by R (their frame kept)."""
    out = {}
    for name, pairs in _LOCAL:
        a = np.array(getattr(b, name), np.float64)
        xy = a[rows, ..., : 2 * pairs].reshape(a[rows].shape[:-1] + (pairs, 2)) @ R.T
        a[rows, ..., : 2 * pairs] = xy.reshape(xy.shape[:-2] + (2 * pairs,))
        out[name] = a.astype(getattr(b, name).dtype)
    return b._replace(**out)


def _abreast(b, rows) -> np.ndarray:
    """[len(rows)] bool: at the last observed step a seen neighbour is abreast of the agent (its
    projection on the agent's heading within 1e-9 m of 0), so that float rounding of the frame
    change decides whether it is in front (influence.py; for an agent standing still, Imp is 1
    behind and 0 in front)."""
    disp = b.obs[rows, -1] - b.obs[rows, -2]
    norm = np.linalg.norm(disp, axis=-1, keepdims=True)
    heading = np.where(norm > 1e-9, disp / np.where(norm > 0, norm, 1.0), [1.0, 0.0])
    proj = np.einsum("rkx,rx->rk", b.nbr[rows, :, -1] - b.obs[rows, None, -1], heading)
    return (b.nbr_mask[rows, :, -1] & (np.abs(proj) < 1e-9)).any(axis=1)


@pytest.mark.parametrize("name", ["pfmap", "pfmap_plus"])
def test_predictions_follow_a_rigid_motion_of_the_scene(scenes, name):
    b0, b1, b2 = scenes
    R = _rot(ANGLE)
    predict = methods.make(name, methods.Context(window=WINDOW, scene="hotel"))
    p0, p1, p2 = predict(b0), predict(b1), predict(b2)
    own = _own_heading(b0)
    still = np.flatnonzero(~own)
    assert own.sum() >= 0.8 * own.size and still.size >= 10  # hotel has many agents standing still
    # a translation: every agent, the standing ones too
    err = np.abs((p2 - SHIFT) - p0).max(axis=(1, 2))
    assert err.max() <= TOL_M, (name, np.flatnonzero(err > TOL_M), float(err.max()))
    # a rotation: every agent with a heading of its own
    err = np.abs((p1 - SHIFT) @ R - p0).max(axis=(1, 2))  # R^T (y - t), row vectors
    bad = np.flatnonzero(own & (err > TOL_M))
    explained = _abreast(b0, bad) if name == "pfmap" else np.zeros(len(bad), bool)
    assert explained.all() and len(bad) <= 2, (name, bad[~explained], err[bad])
    # a rotation, agents that never moved: they keep the world axes as their frame ...
    np.testing.assert_array_equal(b0.rotation[still], np.broadcast_to(np.eye(2), (still.size, 2, 2)))
    np.testing.assert_array_equal(b1.rotation[still], b0.rotation[still])
    # ... so their inputs turn with the scene: the prediction is that of their inputs turned by R
    turned = predict(_turned_inputs(b0, R, still))
    want = (turned[still] - b0.origin[still, None]) + b1.origin[still, None]
    err = np.abs(p1[still] - want).max(axis=(1, 2))
    assert err.max() <= TOL_M, (name, still[err > TOL_M], float(err.max()))
